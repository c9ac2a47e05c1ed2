"""Start and always stop a headless franky-sim server (``python -m franky_sim.run_server``).

libfranka's ports are fixed (TCP 1337 robot, 1338 gripper), so a free *address* is chosen
instead: franky-sim binds any 127.x.y.z loopback address (``--hostname``), and
:func:`free_loopback` returns the first one whose ports 1337 and 1338 are free.

>>> with FrankySim() as sim:                     # doctest: +SKIP
...     robot = connect(sim.hostname)
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from typing import Any

from dsmotion.errors import DsmotionError

__all__ = ["FRANKA_PORTS", "FrankySim", "FrankySimError", "free_loopback", "port_free"]

FRANKA_PORTS = (1337, 1338)


class FrankySimError(DsmotionError, RuntimeError):
    """franky-sim did not start (or its address is taken)."""


def port_free(host: str, port: int) -> bool:
    """True if TCP ``host:port`` can be bound as franky-sim binds it (``SO_REUSEADDR``: a
    listener makes it taken, a connection in TIME_WAIT does not)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_loopback(max_tries: int = 64) -> str:
    """The first 127.0.0.z (z = 1, 2, ...) whose ports 1337 and 1338 are free."""
    for z in range(1, max_tries + 1):
        h = f"127.0.0.{z}"
        if all(port_free(h, p) for p in FRANKA_PORTS):
            return h
    raise FrankySimError(
        f"no free loopback address for franky-sim: ports {FRANKA_PORTS} are taken on "
        f"127.0.0.1..127.0.0.{max_tries}"
    )


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: SIGTERM to the server when its parent dies (a killed test run leaves no server)."""
    import ctypes

    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class FrankySim:
    """A franky-sim process (MuJoCo, headless) for the life of a ``with`` block.

    Parameters
    ----------
    hostname : str or None
        Address to bind; None: :func:`free_loopback`.  A given address whose port 1337 or 1338 is
        taken raises :class:`FrankySimError` at once.
    timeout : float
        Seconds to wait for the port to accept.

    The process runs in its own process group; leaving the block (normally, on an exception or
    on KeyboardInterrupt) sends SIGINT, then SIGTERM, then SIGKILL to the group.
    """

    def __init__(self, hostname: str | None = None, timeout: float = 60.0) -> None:
        self.hostname = hostname
        self.timeout = float(timeout)
        self.proc: subprocess.Popen | None = None
        self._log: Any = None

    def start(self) -> FrankySim:
        try:
            import franky_sim  # noqa: F401
        except ImportError as e:
            from .franky_backend import FrankaExtraMissingError

            raise FrankaExtraMissingError(
                f"franky-sim is not installed: pip install 'dsmotion[franka]' ({e})"
            ) from e
        if self.hostname is None:
            self.hostname = free_loopback()
        else:
            taken = [p for p in FRANKA_PORTS if not port_free(self.hostname, p)]
            if taken:
                raise FrankySimError(
                    f"cannot start franky-sim on {self.hostname}: port(s) {taken} already in use "
                    "(another simulator or robot server?)"
                )
        self._log = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-u",
                "-m",
                "franky_sim.run_server",
                "-s",
                "mujoco",
                "--hostname",
                self.hostname,
            ],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )
        deadline = time.monotonic() + self.timeout
        while True:
            if self.proc.poll() is not None:
                out = self.output()
                self.stop()
                raise FrankySimError(
                    f"franky-sim exited with code {self.proc.returncode}: {out[-2000:]}"
                )
            with (
                contextlib.suppress(OSError),
                socket.create_connection((self.hostname, FRANKA_PORTS[0]), timeout=0.5),
            ):
                break
            if time.monotonic() > deadline:
                out = self.output()
                self.stop()
                raise FrankySimError(
                    f"franky-sim did not accept on {self.hostname}:{FRANKA_PORTS[0]} within "
                    f"{self.timeout:g} s: {out[-2000:]}"
                )
            time.sleep(0.2)
        return self

    def output(self) -> str:
        """What the server printed so far."""
        if self._log is None:
            return ""
        try:
            self._log.flush()
            self._log.seek(0)
            return self._log.read()
        except (OSError, ValueError):
            return ""

    def stop(self) -> None:
        """Stop the process group (SIGINT, SIGTERM, SIGKILL, 5 s each); idempotent."""
        p = self.proc
        if p is not None and p.poll() is None:
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.pid, sig)
                try:
                    p.wait(timeout=5.0)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if p is not None and p.poll() is not None:
            # children left in the group (none expected): make sure
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
        if self._log is not None:
            with contextlib.suppress(OSError, ValueError):
                self._log.close()
            self._log = None

    def __enter__(self) -> FrankySim:
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc: object) -> None:
        self.stop()
