"""Learn diffeomorphic models on a few LASA shapes and save them as model files.

The files feed the chain rows of ``cargo bench -p dsmotion-core`` (typical learnt chains beside
the random benchmark chain) and the bit-identity test of the skipping chain evaluation
(``rust/core/tests/chain_skip.rs``). They are models learnt from the data, not the data.

Run: ``python benches/make_lasa_chains.py [--out benches/data/lasa_diffeo]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dsmotion.data.lasa import load_lasa
from dsmotion.learners import make_learner

SHAPES = ("Angle", "CShape", "GShape", "Sshape", "Worm")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).parent / "data" / "lasa_diffeo"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in SHAPES:
        model = make_learner("diffeo").fit(load_lasa(name))
        core = getattr(model, "core", model)
        while not hasattr(core, "chain") and hasattr(core, "base"):
            core = core.base  # the learner wraps the chain's DS in a speed limit
        path = out / f"{name}.json"
        core.save(path, metadata={"source": f"LASA {name}, make_learner('diffeo')"})
        print(f"{path}: {len(core.chain)} translations")
    return 0


if __name__ == "__main__":
    sys.exit(main())
