//! `DynamicalSystem` and its subclasses: one Python class per core model type.

use crate::components::{GaussianProcess, TranslationChain};
use crate::convert::{
    self, input_error, scalar, vec1, vec2, vec3, with_finite_point, with_point, IntoPyResult,
};
use dsmotion_core::{
    model::ModelSpec, ChainSpec, DiffeoDs, DiffeoSpec, DsModel, Gmr, GmrSpec, LinearDs, LinearSpec,
    Lmds, LmdsOptions, ModulationKind, Seds, SedsSpec, SpeedLimited, SpeedModulated, SpeedSource,
    VectorField,
};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods};
use pyo3::exceptions::{PyDeprecationWarning, PyTypeError};
use pyo3::prelude::*;
use pyo3::PyClassInitializer;
use std::sync::{Arc, Mutex};

/// Output buffer on the stack for points up to this dimension.
const STACK_DIM: usize = 16;

/// Base class of every model evaluated by the Rust core. Not constructible itself: build one of
/// its subclasses or load a model file with `dsmotion.load_model`.
#[pyclass(subclass, frozen, module = "dsmotion._core")]
pub struct DynamicalSystem {
    pub model: Arc<DsModel>,
    scratch: Mutex<Vec<f64>>,
}

impl DynamicalSystem {
    pub fn new(model: DsModel) -> Self {
        let n = model.scratch_len().max(model.lyapunov_scratch_len());
        DynamicalSystem {
            model: Arc::new(model),
            scratch: Mutex::new(vec![0.0; n]),
        }
    }

    /// Run `f` with the object's scratch buffer (or a fresh one if another thread holds it).
    #[inline]
    fn with_scratch<R>(&self, f: impl FnOnce(&mut [f64]) -> R) -> R {
        match self.scratch.try_lock() {
            Ok(mut s) => f(&mut s),
            Err(_) => {
                let mut s = vec![
                    0.0;
                    self.model
                        .scratch_len()
                        .max(self.model.lyapunov_scratch_len())
                ];
                f(&mut s)
            }
        }
    }

    fn batch<'py>(
        &self,
        py: Python<'py>,
        xs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let d = self.model.dim();
        let (n, data) = convert::batch_data(xs, "xs", d)?;
        let model = self.model.clone();
        let out = py
            .detach(move || {
                let mut out = vec![0.0; n * d];
                model
                    .velocity_batch_parallel(&data, &mut out, crate::batch_threads())
                    .map(|_| out)
            })
            .py()?;
        PyArray1::from_vec(py, out).reshape([n, d])
    }
}

fn shares_memory() -> PyErr {
    input_error(
        "out",
        "shares memory with `x` (or is borrowed elsewhere); pass a separate output array",
    )
}

fn out_borrow_error(e: numpy::BorrowError) -> PyErr {
    match e {
        numpy::BorrowError::NotWriteable => input_error("out", "is not writable"),
        _ => shares_memory(),
    }
}

/// The contiguous data of a writable `out` argument of length `d`.
fn out_slice<'a>(
    rw: &'a mut numpy::PyReadwriteArray1<'_, f64>,
    d: usize,
) -> PyResult<&'a mut [f64]> {
    let o = rw
        .as_slice_mut()
        .map_err(|_| input_error("out", "must be contiguous"))?;
    if o.len() != d {
        return Err(input_error(
            "out",
            format!("has length {}, expected {d}", o.len()),
        ));
    }
    Ok(o)
}

/// Ties a Python subclass to its `DsModel` variant, the one place where the two meet:
/// `Class::init(core)` builds a new object around a typed core model, and `Class::core(slf)`
/// gives that typed model back.
macro_rules! model_class {
    ($class:ident, $variant:ident, $core:ty) => {
        impl $class {
            fn init(core: $core) -> PyClassInitializer<Self> {
                PyClassInitializer::from(DynamicalSystem::new(DsModel::$variant(core)))
                    .add_subclass($class)
            }
            /// The typed core model. Objects of this class are only built by `init` (the class
            /// cannot be subclassed from Python), so the other arm is an internal error, raised
            /// as a TypeError rather than a panic.
            fn core<'a>(slf: &'a Bound<'_, Self>) -> PyResult<&'a $core> {
                match &*slf.as_super().get().model {
                    DsModel::$variant(m) => Ok(m),
                    other => Err(PyTypeError::new_err(format!(
                        "internal error: a {} object holds a {} model",
                        stringify!($class),
                        other.type_name()
                    ))),
                }
            }
        }
    };
}

model_class!(LinearDS, Linear, LinearDs);
model_class!(GMRModel, Gmr, Gmr);
model_class!(SEDSModel, Seds, Seds);
model_class!(DiffeomorphicDS, Diffeomorphic, DiffeoDs);
model_class!(LMDSModel, Lmds, Lmds);
model_class!(SpeedModulatedDS, SpeedModulated, SpeedModulated);
model_class!(SpeedLimitedDS, SpeedLimited, SpeedLimited);

/// Wrap a core model in the Python class of its variant. The match is exhaustive: a new
/// `DsModel` variant does not compile until it has a class here.
pub fn wrap(py: Python<'_>, model: DsModel) -> PyResult<Py<PyAny>> {
    fn new<T: pyo3::PyClass>(py: Python<'_>, init: PyClassInitializer<T>) -> PyResult<Py<PyAny>> {
        Ok(Py::new(py, init)?.into_any())
    }
    match model {
        DsModel::Linear(m) => new(py, LinearDS::init(m)),
        DsModel::Gmr(m) => new(py, GMRModel::init(m)),
        DsModel::Seds(m) => new(py, SEDSModel::init(m)),
        DsModel::Diffeomorphic(m) => new(py, DiffeomorphicDS::init(m)),
        DsModel::Lmds(m) => new(py, LMDSModel::init(m)),
        DsModel::SpeedModulated(m) => new(py, SpeedModulatedDS::init(m)),
        DsModel::SpeedLimited(m) => new(py, SpeedLimitedDS::init(m)),
    }
}

/// The core model inside any `DynamicalSystem` argument.
pub fn model_of(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<DsModel> {
    let ds = obj.cast::<DynamicalSystem>().map_err(|_| {
        convert::param_error(
            name,
            format!(
                "must be a dsmotion model (a DynamicalSystem), got {}",
                type_name(obj)
            ),
        )
    })?;
    Ok((*ds.get().model).clone())
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

fn metadata_value(
    py: Python<'_>,
    metadata: Option<&Bound<'_, PyAny>>,
) -> PyResult<serde_json::Value> {
    match metadata {
        None => Ok(serde_json::Value::Null),
        Some(m) if m.is_none() => Ok(serde_json::Value::Null),
        Some(m) => {
            let text: String = py
                .import("json")?
                .call_method1("dumps", (m,))
                .map_err(|e| {
                    convert::param_error("metadata", format!("is not JSON-serialisable ({e})"))
                })?
                .extract()?;
            serde_json::from_str(&text).map_err(|e| {
                convert::param_error("metadata", format!("is not JSON-serialisable ({e})"))
            })
        }
    }
}

/// The spec as the dict `json.loads` gives for the `model` part of the file, keys in file order.
/// This is the one getter that goes through JSON text, on purpose: the dict is defined as the
/// file's `model` object, and a `serde_json::Value` would sort the keys. The typed parameter
/// getters (`a`, `priors`, ...) read the core's accessors instead.
fn spec_to_py<'py>(py: Python<'py>, spec: &ModelSpec) -> PyResult<Bound<'py, PyAny>> {
    let text =
        serde_json::to_string(spec).map_err(|e| convert::param_error("model", e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

#[pymethods]
impl DynamicalSystem {
    /// State dimension d.
    #[getter]
    fn dim(&self) -> usize {
        self.model.dim()
    }
    /// The model type: "linear", "gmr", "seds", "diffeomorphic", "lmds", "speed_modulated" or
    /// "speed_limited".
    #[getter]
    fn kind(&self) -> &'static str {
        self.model.type_name()
    }
    /// The equilibrium x* (None for a general GMR).
    #[getter]
    fn goal<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.model.goal().map(|g| PyArray1::from_slice(py, g))
    }
    /// The parameters as a plain dict (the `model` part of the model file).
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        spec_to_py(py, &self.model.spec())
    }

    /// f(x) at one point x of shape (d,); returns shape (d,).
    fn velocity<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let d = self.model.dim();
        let mut buf = [0.0f64; STACK_DIM];
        let mut xbuf = [0.0f64; STACK_DIM];
        if d <= STACK_DIM {
            // fast path: a 1-D float64 array, copied to the stack (no NumPy borrow)
            if let Some(r) = convert::copy_point(x, "x", &mut xbuf[..d]) {
                r?;
                let out = &mut buf[..d];
                self.with_scratch(|s| self.model.velocity_into(&xbuf[..d], out, s))
                    .py()?;
                return Ok(PyArray1::from_slice(py, out));
            }
        }
        let mut heap;
        let out: &mut [f64] = if d <= STACK_DIM {
            &mut buf[..d]
        } else {
            heap = vec![0.0; d];
            &mut heap
        };
        with_point(x, "x", d, |x| {
            self.with_scratch(|s| self.model.velocity_into(x, out, s))
                .py()
        })?;
        Ok(PyArray1::from_slice(py, out))
    }

    /// f(x) written into `out` (a writable float64 array of shape (d,)); allocates nothing.
    /// `out` must not share memory with `x` (InvalidInputError naming `out`).
    fn velocity_into(&self, x: &Bound<'_, PyAny>, out: &Bound<'_, PyAny>) -> PyResult<()> {
        let d = self.model.dim();
        let arr = out
            .cast::<PyArray1<f64>>()
            .map_err(|_| input_error("out", "must be a float64 NumPy array of shape (d,)"))?;
        let mut xbuf = [0.0f64; STACK_DIM];
        if d <= STACK_DIM {
            if let Ok(xa) = x.cast::<PyArray1<f64>>() {
                // fast path: x copied to the stack; an overlap of the two arrays' memory is
                // found by comparing their address ranges instead of a second NumPy borrow
                let (a0, a1) = convert::byte_span(xa);
                let (b0, b1) = convert::byte_span(arr);
                if a0 < b1 && b0 < a1 {
                    return Err(shares_memory());
                }
                if let Some(r) = convert::copy_point(x, "x", &mut xbuf[..d]) {
                    r?;
                    let mut rw = arr.try_readwrite().map_err(out_borrow_error)?;
                    let o = out_slice(&mut rw, d)?;
                    return self
                        .with_scratch(|s| self.model.velocity_into(&xbuf[..d], o, s))
                        .py();
                }
            }
        }
        // `x` is borrowed first (read-only, for the whole call): a read-write borrow of an `out`
        // that overlaps it is then refused by NumPy's borrow checker instead of aliasing.
        with_point(x, "x", d, |x| {
            let mut rw = arr.try_readwrite().map_err(out_borrow_error)?;
            let o = out_slice(&mut rw, d)?;
            self.with_scratch(|s| self.model.velocity_into(x, o, s))
                .py()
        })
    }

    /// f at every row of xs, shape (n, d); returns shape (n, d). Releases the GIL.
    fn velocity_batch<'py>(
        &self,
        py: Python<'py>,
        xs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.batch(py, xs)
    }

    /// f(x): a point (d,) gives (d,), a batch (n, d) gives (n, d).
    fn __call__<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let ndim: usize = match x.cast::<numpy::PyUntypedArray>() {
            Ok(a) => numpy::PyUntypedArrayMethods::ndim(a),
            Err(_) => py.import("numpy")?.call_method1("ndim", (x,))?.extract()?,
        };
        match ndim {
            1 => Ok(self.velocity(py, x)?.into_any()),
            2 => Ok(self.batch(py, x)?.into_any()),
            n => Err(input_error(
                "x",
                format!("has {n} dimensions; expected a point (d,) or a batch (n, d)"),
            )),
        }
    }

    /// The model's Lyapunov function V(x) (linear and SEDS: ½‖x − x*‖²; diffeomorphic:
    /// ½‖Φ⁻¹(S(x − x*))‖²; speed modulation and speed limit: their base's). None where the model
    /// has none. Finite wherever the value is below 1.8e308 (computed without overflow); beyond
    /// that InvalidInputError naming `x`, never inf.
    fn lyapunov(&self, x: &Bound<'_, PyAny>) -> PyResult<Option<f64>> {
        let d = self.model.dim();
        with_finite_point(x, "x", d, |x| {
            self.with_scratch(|s| self.model.lyapunov(x, s)).py()
        })
    }

    /// V at every row of xs (n, d); returns (n,), or None where the model has no Lyapunov function.
    fn lyapunov_batch<'py>(
        &self,
        py: Python<'py>,
        xs: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        let d = self.model.dim();
        let (n, data) = convert::batch_data(xs, "xs", d)?;
        convert::finite_rows("xs", &data, d)?;
        let model = self.model.clone();
        let res = py
            .detach(
                move || -> Result<Option<Vec<f64>>, dsmotion_core::CoreError> {
                    let mut s = vec![0.0; model.lyapunov_scratch_len()];
                    let mut out = Vec::with_capacity(n);
                    for (i, x) in data.chunks_exact(d).enumerate() {
                        let v = model.lyapunov(x, &mut s).map_err(|e| match e {
                            dsmotion_core::CoreError::InvalidInput { reason, .. } => {
                                dsmotion_core::CoreError::input(format!("xs[{i}]"), reason)
                            }
                            other => other,
                        })?;
                        match v {
                            Some(v) => out.push(v),
                            None => return Ok(None),
                        }
                    }
                    Ok(Some(out))
                },
            )
            .py()?;
        Ok(res.map(|v| PyArray1::from_vec(py, v)))
    }

    /// The model file document as a JSON string.
    #[pyo3(signature = (metadata=None))]
    fn to_json(&self, py: Python<'_>, metadata: Option<&Bound<'_, PyAny>>) -> PyResult<String> {
        self.model.to_json(metadata_value(py, metadata)?).py()
    }

    /// Write the model file atomically (temporary file + rename). `metadata`: any JSON-serialisable
    /// object stored beside the parameters.
    #[pyo3(signature = (path, metadata=None))]
    fn save(
        &self,
        py: Python<'_>,
        path: &Bound<'_, PyAny>,
        metadata: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let path = convert::path(path, "path")?;
        let meta = metadata_value(py, metadata)?;
        let model = self.model.clone();
        py.detach(move || model.save(&path, meta)).py()
    }

    /// Benchmark helper: mean nanoseconds per single-point evaluation inside Rust (no Python in
    /// the loop), cycling over the rows of `xs` for `calls` calls. Releases the GIL. `full=True`
    /// times a diffeomorphic DS evaluating every translation (the path before the exact skip;
    /// same results bit for bit), for before/after tables.
    #[pyo3(signature = (xs, calls=None, full=false), text_signature = "($self, xs, calls=100000, full=False)")]
    fn _time_velocity_ns(
        &self,
        py: Python<'_>,
        xs: &Bound<'_, PyAny>,
        calls: Option<&Bound<'_, PyAny>>,
        full: bool,
    ) -> PyResult<f64> {
        let calls = match calls {
            Some(c) => convert::count(c, "calls", convert::Role::Input)?,
            None => 100_000,
        };
        let d = self.model.dim();
        let (n, data) = convert::batch_data(xs, "xs", d)?;
        let model = self.model.clone();
        py.detach(move || {
            let mut ws = dsmotion_core::Workspace::for_field(&*model);
            let mut out = vec![0.0; d];
            let t = std::time::Instant::now();
            for i in 0..calls.max(1) {
                let r = i % n;
                let x = std::hint::black_box(&data[r * d..(r + 1) * d]);
                match (&*model, full) {
                    (DsModel::Diffeomorphic(m), true) => {
                        m.eval_full(x, &mut out, ws.scratch_mut())?;
                    }
                    _ => ws.velocity(&*model, x, &mut out)?,
                }
                std::hint::black_box(&out);
            }
            Ok(t.elapsed().as_secs_f64() * 1e9 / calls.max(1) as f64)
        })
        .py()
    }

    /// Benchmark helper: nanoseconds for one evaluation of the batch `xs` inside Rust (GIL
    /// released) along `path`: "rows" (row by row on one thread, the path before the
    /// structure-of-arrays kernel), "kernel" (the batch kernel on one thread), "parallel"
    /// (what `velocity_batch` runs), "libm" (a SEDS/GMR batch kernel with libm's `exp` for the
    /// weights, the kernel before the branch-free exponential; other models: "kernel"),
    /// "portable" (the SEDS/GMR blocked kernel without its AVX2 path, one thread) or "previous"
    /// (the SEDS/GMR kernel before the blocked one, one thread: what `velocity_batch` ran for
    /// them; other models: "kernel").
    #[pyo3(signature = (xs, path))]
    fn _time_batch_ns(&self, py: Python<'_>, xs: &Bound<'_, PyAny>, path: &str) -> PyResult<f64> {
        let d = self.model.dim();
        let (n, data) = convert::batch_data(xs, "xs", d)?;
        let which = match path {
            "rows" => 0,
            "kernel" => 1,
            "parallel" => 2,
            "libm" => 3,
            "portable" => 4,
            "previous" => 5,
            other => {
                return Err(input_error(
                    "path",
                    format!(
                        "is {other:?}; expected \"rows\", \"kernel\", \"parallel\", \"libm\", \
                         \"portable\" or \"previous\""
                    ),
                ))
            }
        };
        let model = self.model.clone();
        py.detach(move || {
            let mut out = vec![0.0; n * d];
            let mut ws = dsmotion_core::Workspace::for_field(&*model);
            let t = std::time::Instant::now();
            match which {
                0 => {
                    for (x, o) in data.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
                        ws.velocity(&*model, x, o)?;
                    }
                }
                1 => model.velocity_batch(&data, &mut out)?,
                3 => match &*model {
                    DsModel::Seds(m) => m.mixture().mean_batch_libm(&data, &mut out),
                    DsModel::Gmr(m) if m.output_dim() == d => {
                        m.mixture().mean_batch_libm(&data, &mut out)
                    }
                    _ => model.velocity_batch(&data, &mut out)?,
                },
                4 | 5 => {
                    let mix = match &*model {
                        DsModel::Seds(m) => Some(m.mixture()),
                        DsModel::Gmr(m) if m.output_dim() == d => Some(m.mixture()),
                        _ => None,
                    };
                    match (mix, which) {
                        (Some(m), 4) => m.mean_batch_portable(&data, &mut out),
                        (Some(m), _) => m.mean_batch_previous(&data, &mut out),
                        (None, _) => model.velocity_batch(&data, &mut out)?,
                    }
                }
                _ => model.velocity_batch_parallel(&data, &mut out, crate::batch_threads())?,
            }
            std::hint::black_box(&out);
            Ok(t.elapsed().as_secs_f64() * 1e9)
        })
        .py()
    }

    /// Benchmark helper: `velocity` along its general path (a NumPy borrow of `x`, as before the
    /// fast path for 1-D float64 input), for before/after tables of the call overhead.
    fn _velocity_general<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let d = self.model.dim();
        let mut buf = [0.0f64; STACK_DIM];
        let mut heap;
        let out: &mut [f64] = if d <= STACK_DIM {
            &mut buf[..d]
        } else {
            heap = vec![0.0; d];
            &mut heap
        };
        with_point(x, "x", d, |x| {
            self.with_scratch(|s| self.model.velocity_into(x, out, s))
                .py()
        })?;
        Ok(PyArray1::from_slice(py, out))
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let f = py.import("dsmotion._core")?.getattr("model_from_json")?;
        Ok((f, (self.model.to_json(serde_json::Value::Null).py()?,)))
    }

    fn __repr__(&self) -> String {
        let extra = match &*self.model {
            DsModel::Seds(m) => format!(", n_components={}", m.mixture().n_components()),
            DsModel::Gmr(m) => format!(", n_components={}", m.mixture().n_components()),
            DsModel::Diffeomorphic(m) => format!(", n_translations={}", m.chain().len()),
            DsModel::Lmds(m) => format!(
                ", base={}, gp_points={}",
                m.base().type_name(),
                m.gp().n_points()
            ),
            DsModel::SpeedModulated(m) => format!(", base={}", m.base().type_name()),
            DsModel::SpeedLimited(m) => format!(
                ", base={}, max_speed={}",
                m.base().type_name(),
                m.max_speed()
            ),
            DsModel::Linear(_) => String::new(),
        };
        format!(
            "<dsmotion {} model, dim={}{}>",
            self.model.type_name(),
            self.model.dim(),
            extra
        )
    }
}

/// Linear DS f(x) = A (x − x*), with A + Aᵀ negative definite.
#[pyclass(extends = DynamicalSystem, frozen, module = "dsmotion._core")]
pub struct LinearDS;

#[pymethods]
impl LinearDS {
    #[new]
    fn new(a: &Bound<'_, PyAny>, goal: &Bound<'_, PyAny>) -> PyResult<PyClassInitializer<Self>> {
        let spec = LinearSpec {
            a: vec2(a, "a")?,
            goal: vec1(goal, "goal")?,
        };
        Ok(Self::init(LinearDs::new(&spec).py()?))
    }
    /// A, shape (d, d).
    #[getter]
    fn a<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = Self::core(slf)?;
        PyArray1::from_slice(slf.py(), m.matrix()).reshape([m.dim(), m.dim()])
    }
    /// ∂f/∂x = A.
    fn jacobian<'py>(
        slf: &Bound<'py, Self>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = Self::core(slf)?;
        let d = m.dim();
        with_point(x, "x", d, |_| Ok(()))?;
        PyArray1::from_slice(slf.py(), m.matrix()).reshape([d, d])
    }
}

fn mixture_jacobian<'py>(
    py: Python<'py>,
    mix: &dsmotion_core::Mixture,
    x: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (d, m) = (mix.input_dim(), mix.output_dim());
    let mut jac = vec![0.0; m * d];
    let mut s = vec![0.0; mix.jacobian_scratch_len()];
    with_finite_point(x, "x", d, |x| {
        mix.jacobian_into(x, &mut jac, &mut s);
        convert::finite_result("x", "the Jacobian", &jac)
    })?;
    PyArray1::from_vec(py, jac).reshape([m, d])
}

fn mixture_responsibilities<'py>(
    py: Python<'py>,
    mix: &dsmotion_core::Mixture,
    x: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let d = mix.input_dim();
    let mut h = vec![0.0; mix.n_components()];
    let mut z = vec![0.0; d];
    with_finite_point(x, "x", d, |x| {
        mix.responsibilities(x, &mut h, &mut z);
        if h.iter().any(|v| !v.is_finite()) {
            return Err(input_error(
                "x",
                "the responsibilities are not finite at this point (the quadratic forms overflow)",
            ));
        }
        Ok(())
    })?;
    Ok(PyArray1::from_vec(py, h))
}

/// General Gaussian mixture regression f(x) = Σ h_k(x) (A_k x + b_k) (no stability guarantee).
/// `slopes` (K, m, d) and `offsets` (K, m); m may differ from d (then use `predict`).
#[pyclass(extends = DynamicalSystem, frozen, module = "dsmotion._core")]
pub struct GMRModel;

#[pymethods]
impl GMRModel {
    #[new]
    fn new(
        priors: &Bound<'_, PyAny>,
        means: &Bound<'_, PyAny>,
        covariances: &Bound<'_, PyAny>,
        slopes: &Bound<'_, PyAny>,
        offsets: &Bound<'_, PyAny>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let spec = GmrSpec {
            priors: vec1(priors, "priors")?,
            means: vec2(means, "means")?,
            covariances: vec3(covariances, "covariances")?,
            slopes: vec3(slopes, "slopes")?,
            offsets: vec2(offsets, "offsets")?,
        };
        Ok(Self::init(Gmr::new(&spec).py()?))
    }
    #[getter]
    fn n_components(slf: &Bound<'_, Self>) -> PyResult<usize> {
        Ok(Self::core(slf)?.mixture().n_components())
    }
    #[getter]
    fn output_dim(slf: &Bound<'_, Self>) -> PyResult<usize> {
        Ok(Self::core(slf)?.output_dim())
    }
    /// Posterior mean (m,) at x (d,), for any output dimension m.
    fn predict<'py>(
        slf: &Bound<'py, Self>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let m = Self::core(slf)?;
        let mut out = vec![0.0; m.output_dim()];
        let mut s = vec![0.0; m.scratch_len()];
        with_finite_point(x, "x", m.dim(), |x| {
            m.predict_into(x, &mut out, &mut s);
            convert::finite_result("x", "the prediction", &out)
        })?;
        Ok(PyArray1::from_vec(slf.py(), out))
    }
    /// Posterior responsibilities h_k(x), shape (K,).
    fn responsibilities<'py>(
        slf: &Bound<'py, Self>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        mixture_responsibilities(slf.py(), Self::core(slf)?.mixture(), x)
    }
    /// ∂f/∂x, shape (m, d).
    fn jacobian<'py>(
        slf: &Bound<'py, Self>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        mixture_jacobian(slf.py(), Self::core(slf)?.mixture(), x)
    }
}

/// SEDS: f(x) = Σ h_k(x) A_k (x − x*) with every A_k + A_kᵀ negative definite (globally
/// asymptotically stable, V(x) = ½‖x − x*‖²).
#[pyclass(extends = DynamicalSystem, frozen, module = "dsmotion._core")]
pub struct SEDSModel;

#[pymethods]
impl SEDSModel {
    #[new]
    fn new(
        priors: &Bound<'_, PyAny>,
        means: &Bound<'_, PyAny>,
        covariances: &Bound<'_, PyAny>,
        a: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let spec = SedsSpec {
            priors: vec1(priors, "priors")?,
            means: vec2(means, "means")?,
            covariances: vec3(covariances, "covariances")?,
            a: vec3(a, "a")?,
            goal: vec1(goal, "goal")?,
        };
        Ok(Self::init(Seds::new(&spec).py()?))
    }
    #[getter]
    fn n_components(slf: &Bound<'_, Self>) -> PyResult<usize> {
        Ok(Self::core(slf)?.mixture().n_components())
    }
    /// The priors π_k as given (not renormalised), shape (K,).
    #[getter]
    fn priors<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(PyArray1::from_vec(slf.py(), Self::core(slf)?.spec().priors))
    }
    /// The means μ_k, shape (K, d).
    #[getter]
    fn means<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = Self::core(slf)?;
        convert::array2(slf.py(), &m.spec().means, m.dim())
    }
    /// The covariances Σ_k, shape (K, d, d).
    #[getter]
    fn covariances<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let m = Self::core(slf)?;
        convert::array3(slf.py(), &m.spec().covariances, m.dim(), m.dim())
    }
    /// The matrices A_k, shape (K, d, d).
    #[getter]
    fn a<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let m = Self::core(slf)?;
        let (k, d) = (m.mixture().n_components(), m.dim());
        PyArray1::from_slice(slf.py(), m.mixture().slopes()).reshape([k, d, d])
    }
    /// Posterior responsibilities h_k(x), shape (K,).
    fn responsibilities<'py>(
        slf: &Bound<'py, Self>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        mixture_responsibilities(slf.py(), Self::core(slf)?.mixture(), x)
    }
    /// ∂f/∂x, shape (d, d).
    fn jacobian<'py>(
        slf: &Bound<'py, Self>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        mixture_jacobian(slf.py(), Self::core(slf)?.mixture(), x)
    }
}

/// Diffeomorphic DS f(x) = −S⁻¹ J_Φ(y) B y, y = Φ⁻¹(S (x − x*)) (Ahonen 2018, Eq. 3.32).
#[pyclass(extends = DynamicalSystem, frozen, module = "dsmotion._core")]
pub struct DiffeomorphicDS;

#[pymethods]
impl DiffeomorphicDS {
    #[new]
    #[pyo3(signature = (chain, goal, scaling=None, base=None))]
    fn new(
        chain: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
        scaling: Option<&Bound<'_, PyAny>>,
        base: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let chain_spec: ChainSpec = match chain.cast::<TranslationChain>() {
            Ok(c) => c.get().chain.spec(),
            Err(_) => {
                return Err(convert::param_error(
                    "chain",
                    format!("must be a TranslationChain, got {}", type_name(chain)),
                ))
            }
        };
        let spec = DiffeoSpec {
            chain: chain_spec,
            goal: vec1(goal, "goal")?,
            scaling: scaling
                .filter(|s| !s.is_none())
                .map(|s| vec2(s, "scaling"))
                .transpose()?,
            base: base
                .filter(|s| !s.is_none())
                .map(|s| vec2(s, "base"))
                .transpose()?,
        };
        Ok(Self::init(DiffeoDs::new(&spec).py()?))
    }
    /// The chain Φ.
    #[getter]
    fn chain(slf: &Bound<'_, Self>) -> PyResult<TranslationChain> {
        Ok(TranslationChain {
            chain: Self::core(slf)?.chain().clone(),
        })
    }
    /// y = Φ⁻¹(S (x − x*)), the state of the base system ẏ = −B y.
    fn latent<'py>(
        slf: &Bound<'py, Self>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let m = Self::core(slf)?;
        let d = m.dim();
        let mut y = vec![0.0; d];
        let mut s = vec![0.0; 2 * d];
        with_finite_point(x, "x", d, |x| {
            m.latent_into(x, &mut y, &mut s).py()?;
            convert::finite_result("x", "the latent state", &y)
        })?;
        Ok(PyArray1::from_vec(slf.py(), y))
    }
}

/// LMDS: ẋ = (1 + κ̃(x)) R(x) f(x) over any base model (Ahonen 2018, Sec. 3.3).
#[pyclass(extends = DynamicalSystem, frozen, module = "dsmotion._core")]
pub struct LMDSModel;

#[pymethods]
impl LMDSModel {
    #[new]
    #[pyo3(
        signature = (base, gp, kind, goal=None, goal_radius=None, blend_width=None, kappa_min=None, kappa_max=None),
        text_signature = "(base, gp, kind, goal=None, goal_radius=0.0, blend_width=0.0, kappa_min=-0.9, kappa_max=None)"
    )]
    fn new(
        base: &Bound<'_, PyAny>,
        gp: &Bound<'_, PyAny>,
        kind: &Bound<'_, PyAny>,
        goal: Option<&Bound<'_, PyAny>>,
        goal_radius: Option<&Bound<'_, PyAny>>,
        blend_width: Option<&Bound<'_, PyAny>>,
        kappa_min: Option<&Bound<'_, PyAny>>,
        kappa_max: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let kind = convert::text(kind, "kind", convert::Role::Parameter)?;
        let kind = kind.as_str();
        let goal_radius = convert::scalar_or(goal_radius, "goal_radius", 0.0)?;
        let blend_width = convert::scalar_or(blend_width, "blend_width", 0.0)?;
        let kappa_min = convert::scalar_or(kappa_min, "kappa_min", -0.9)?;
        let kappa_max = match kappa_max.filter(|k| !k.is_none()) {
            Some(k) => Some(scalar(k, "kappa_max")?),
            None => None,
        };
        let base_model = model_of(base, "base")?;
        let gp = gp
            .cast::<GaussianProcess>()
            .map_err(|_| {
                convert::param_error(
                    "gp",
                    format!("must be a GaussianProcess, got {}", type_name(gp)),
                )
            })?
            .get()
            .gp
            .clone();
        let kind = ModulationKind::parse(kind).py()?;
        let goal = match goal.filter(|g| !g.is_none()) {
            Some(g) => vec1(g, "goal")?,
            None => base_model
                .goal()
                .ok_or_else(|| {
                    convert::param_error("goal", "is required: the base model has no goal")
                })?
                .to_vec(),
        };
        let opts = LmdsOptions {
            kind,
            goal,
            goal_radius,
            blend_width,
            kappa_min,
            kappa_max,
        };
        Ok(Self::init(Lmds::new(base_model, gp, opts).py()?))
    }
    /// The base model (a copy).
    #[getter]
    fn base(slf: &Bound<'_, Self>) -> PyResult<Py<PyAny>> {
        wrap(slf.py(), Self::core(slf)?.base().clone())
    }
    /// The modulation GP.
    #[getter]
    fn gp(slf: &Bound<'_, Self>) -> PyResult<GaussianProcess> {
        Ok(GaussianProcess {
            gp: Self::core(slf)?.gp().clone(),
        })
    }
    /// The modulation matrix M(x) = (1 + κ̃(x)) R(x), shape (d, d).
    fn modulation<'py>(
        slf: &Bound<'py, Self>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = Self::core(slf)?;
        let d = m.dim();
        let mut mm = vec![0.0; d * d];
        let mut s = vec![0.0; m.modulation_scratch_len()];
        with_finite_point(x, "x", d, |x| {
            m.modulation_into(x, &mut mm, &mut s);
            convert::finite_result("x", "the modulation matrix", &mm)
        })?;
        PyArray1::from_vec(slf.py(), mm).reshape([d, d])
    }
}

/// Speed modulation g(x) = μ(x) f(x)/(‖f(x)‖ + ε) (Ahonen 2018, Def. 2.18). `speed`: a positive
/// float, a GaussianProcess or a GMRModel (first output is μ_raw).
#[pyclass(extends = DynamicalSystem, frozen, module = "dsmotion._core")]
pub struct SpeedModulatedDS;

#[pymethods]
impl SpeedModulatedDS {
    #[new]
    #[pyo3(
        signature = (base, speed, goal=None, floor=None, epsilon=None, brake_radius=None),
        text_signature = "(base, speed, goal=None, floor=0.001, epsilon=1e-06, brake_radius=0.0)"
    )]
    fn new(
        base: &Bound<'_, PyAny>,
        speed: &Bound<'_, PyAny>,
        goal: Option<&Bound<'_, PyAny>>,
        floor: Option<&Bound<'_, PyAny>>,
        epsilon: Option<&Bound<'_, PyAny>>,
        brake_radius: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let floor = convert::scalar_or(floor, "floor", 1e-3)?;
        let epsilon = convert::scalar_or(epsilon, "epsilon", 1e-6)?;
        let brake_radius = convert::scalar_or(brake_radius, "brake_radius", 0.0)?;
        let base_model = model_of(base, "base")?;
        let d = base_model.dim();
        let source = if let Ok(g) = speed.cast::<GaussianProcess>() {
            // the GP as built (its factors and weights computed once), not rebuilt from its spec
            SpeedSource::checked(SpeedSource::Gp(g.get().gp.clone()), d).py()?
        } else if let Ok(ds) = speed.cast::<DynamicalSystem>() {
            match &*ds.get().model {
                DsModel::Gmr(g) => {
                    SpeedSource::from_spec(&dsmotion_core::SpeedSpec::Gmr { gmr: g.spec() }, d)
                        .py()?
                }
                other => {
                    return Err(convert::param_error(
                        "speed",
                        format!(
                            "a model used as speed must be a GMRModel, got a {} model",
                            other.type_name()
                        ),
                    ))
                }
            }
        } else {
            SpeedSource::from_spec(
                &dsmotion_core::SpeedSpec::Constant {
                    value: scalar(speed, "speed")?,
                },
                d,
            )
            .py()?
        };
        let goal = match goal.filter(|g| !g.is_none()) {
            Some(g) => vec1(g, "goal")?,
            None => base_model
                .goal()
                .ok_or_else(|| {
                    convert::param_error("goal", "is required: the base model has no goal")
                })?
                .to_vec(),
        };
        let m = SpeedModulated::new(base_model, source, goal, floor, epsilon, brake_radius).py()?;
        Ok(Self::init(m))
    }
    /// The base model (a copy).
    #[getter]
    fn base(slf: &Bound<'_, Self>) -> PyResult<Py<PyAny>> {
        wrap(slf.py(), Self::core(slf)?.base().clone())
    }
    /// μ(x), the commanded speed at x.
    fn speed(slf: &Bound<'_, Self>, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let m = Self::core(slf)?;
        let mut s = vec![0.0; m.scratch_len()];
        with_finite_point(x, "x", m.dim(), |x| {
            let v = m.speed_at(x, &mut s);
            convert::finite_result("x", "the speed", &[v])?;
            Ok(v)
        })
    }
}

/// Speed limit f(x) = f_b(x) · min(1, max_speed / ‖f_b(x)‖) over any base model: a positive
/// scalar times f_b, so every Lyapunov function of the base still proves stability
/// (docs/math.md, "Speed limit"). Where the base is slower than max_speed, f = f_b exactly.
#[pyclass(extends = DynamicalSystem, frozen, module = "dsmotion._core")]
pub struct SpeedLimitedDS;

#[pymethods]
impl SpeedLimitedDS {
    #[new]
    fn new(
        base: &Bound<'_, PyAny>,
        max_speed: &Bound<'_, PyAny>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let base_model = model_of(base, "base")?;
        let v = scalar(max_speed, "max_speed")?;
        let m = SpeedLimited::new(base_model, v).py()?;
        Ok(Self::init(m))
    }
    /// The base model (a copy).
    #[getter]
    fn base(slf: &Bound<'_, Self>) -> PyResult<Py<PyAny>> {
        wrap(slf.py(), Self::core(slf)?.base().clone())
    }
    /// The speed limit v_max (> 0, in the units of the state per second).
    #[getter]
    fn max_speed(slf: &Bound<'_, Self>) -> PyResult<f64> {
        Ok(Self::core(slf)?.max_speed())
    }
    /// ∂f/∂x, shape (d, d), where the base has a closed-form Jacobian (linear, SEDS, GMR or a
    /// speed limit over one of them): J_b where ‖f_b‖ ≤ v_max, else c (I − u uᵀ) J_b with
    /// c = v_max/‖f_b‖, u = f_b/‖f_b‖. Raises InvalidInputError for other bases.
    fn jacobian<'py>(
        slf: &Bound<'py, Self>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let model = &*slf.as_super().get().model;
        let base_kind = Self::core(slf)?.base().type_name();
        let d = model.dim();
        let mut jac = vec![0.0; d * d];
        let mut s = vec![0.0; model.jacobian_scratch_len()];
        with_finite_point(x, "x", d, |x| {
            if !model.jacobian_into(x, &mut jac, &mut s).py()? {
                return Err(input_error(
                    "self",
                    format!("has no closed-form Jacobian: its base is a {base_kind} model"),
                ));
            }
            convert::finite_result("x", "the Jacobian", &jac)
        })?;
        PyArray1::from_vec(slf.py(), jac).reshape([d, d])
    }
}

/// Parse a model document (JSON text) into the model's class.
#[pyfunction]
pub fn model_from_json(py: Python<'_>, text: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    let text = convert::text(text, "text", convert::Role::Input)?;
    let (m, _) = DsModel::from_json(&text).py()?;
    wrap(py, m)
}

/// Read and validate a model file (GIL released): the model and its metadata.
fn load(py: Python<'_>, path: &Bound<'_, PyAny>) -> PyResult<(Py<PyAny>, serde_json::Value)> {
    let path = convert::path(path, "path")?;
    let (m, meta) = py.detach(move || DsModel::load(&path)).py()?;
    Ok((wrap(py, m)?, meta))
}

/// Load a model file written by `save`; returns the model. `with_metadata` is deprecated
/// (DeprecationWarning): `with_metadata=True` still returns `(model, metadata)` as before; use
/// `load_model_with_metadata` instead.
#[pyfunction]
#[pyo3(signature = (path, with_metadata=None), text_signature = "(path, with_metadata=False)")]
pub fn load_model(
    py: Python<'_>,
    path: &Bound<'_, PyAny>,
    with_metadata: Option<&Bound<'_, PyAny>>,
) -> PyResult<Py<PyAny>> {
    let deprecated = with_metadata.is_some();
    let with_metadata = convert::flag(with_metadata, "with_metadata", false)?;
    if deprecated {
        PyErr::warn(
            py,
            &py.get_type::<PyDeprecationWarning>(),
            c"load_model(path, with_metadata=...) is deprecated: use load_model(path) for the model \
and load_model_with_metadata(path) for (model, metadata)",
            1,
        )?;
    }
    if with_metadata {
        let (model, meta) = load_model_with_metadata(py, path)?;
        let t = pyo3::types::PyTuple::new(py, [model.into_bound(py), meta])?;
        Ok(t.into_any().unbind())
    } else {
        Ok(load(py, path)?.0)
    }
}

/// Load a model file written by `save`; returns `(model, metadata)`, metadata being the JSON
/// object stored with `save(path, metadata)` (None if there was none).
#[pyfunction]
pub fn load_model_with_metadata<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
) -> PyResult<(Py<PyAny>, Bound<'py, PyAny>)> {
    let (model, meta) = load(py, path)?;
    Ok((model, convert::json_to_py(py, &meta)?))
}

/// A parameter of 7 numbers (one per joint).
pub(crate) fn array7(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; 7]> {
    let v = vec1(obj, name)?;
    v.as_slice()
        .try_into()
        .map_err(|_| convert::param_error(name, format!("has length {}, expected 7", v.len())))
}

/// The PC-side controller step of the 1 kHz loop in one call (`dsmotion_core::ik`): the DS
/// velocity at the TCP (checked), the soft start and speed cap, the orientation hold and the
/// damped least-squares IK, read from and written to the loop's row array in place (allocates
/// nothing). Built by `dsmotion.robot.loop.controller`; not a public API.
#[pyclass(frozen, module = "dsmotion._core")]
pub struct ControllerKernel {
    model: Arc<DsModel>,
    ik: dsmotion_core::ik::DlsIk,
    max_speed2: f64,
    vcap: f64,
    o_gain: f64,
    /// Offsets into the row: q (7), x (3), oerr (3), task (6), qd_ik (7).
    offsets: [usize; 5],
    scratch: Mutex<Vec<f64>>,
    /// The orientation hold's R_d (row-major), when the kernel computes the orientation error.
    r_desired: Option<[[f64; 3]; 3]>,
}

/// A (3, 3) float64 array as row-major rows.
fn matrix3(a: &Bound<'_, PyArray2<f64>>, name: &str) -> PyResult<[[f64; 3]; 3]> {
    let ro = a
        .try_readonly()
        .map_err(|_| input_error(name, "is being written elsewhere"))?;
    let v = ro.as_array();
    if v.shape() != [3, 3] {
        return Err(input_error(
            name,
            format!("has shape {:?}, expected (3, 3)", v.shape()),
        ));
    }
    let mut m = [[0.0; 3]; 3];
    for ((r, c), x) in v.indexed_iter() {
        m[r][c] = *x;
    }
    Ok(m)
}

#[pymethods]
impl ControllerKernel {
    #[new]
    #[pyo3(signature = (model, lo, hi, kl, k_q, damping2, inv_vmax, vmin2, orientation_gain, max_model_speed, max_cartesian_speed, offsets, r_desired=None))]
    fn new(
        model: &Bound<'_, PyAny>,
        lo: &Bound<'_, PyAny>,
        hi: &Bound<'_, PyAny>,
        kl: &Bound<'_, PyAny>,
        k_q: &Bound<'_, PyAny>,
        damping2: &Bound<'_, PyAny>,
        inv_vmax: &Bound<'_, PyAny>,
        vmin2: &Bound<'_, PyAny>,
        orientation_gain: &Bound<'_, PyAny>,
        max_model_speed: &Bound<'_, PyAny>,
        max_cartesian_speed: &Bound<'_, PyAny>,
        offsets: (usize, usize, usize, usize, usize),
        r_desired: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let r_desired = match r_desired {
            None => None,
            Some(r) => {
                let v = vec2(r, "r_desired")?;
                let ok = v.len() == 3 && v.iter().all(|row| row.len() == 3);
                if !ok || v.iter().flatten().any(|x| !x.is_finite()) {
                    return Err(convert::param_error(
                        "r_desired",
                        "must be a finite 3 x 3 rotation matrix",
                    ));
                }
                Some([0, 1, 2].map(|i| [v[i][0], v[i][1], v[i][2]]))
            }
        };
        let ds = model.cast::<DynamicalSystem>().map_err(|_| {
            convert::param_error(
                "model",
                format!("must be a DynamicalSystem, got {}", type_name(model)),
            )
        })?;
        let m = ds.get().model.clone();
        if m.dim() != 3 {
            return Err(convert::param_error(
                "model",
                format!("has dim {}, expected 3", m.dim()),
            ));
        }
        let ik = dsmotion_core::ik::DlsIk::new(
            array7(lo, "lo")?,
            array7(hi, "hi")?,
            scalar(kl, "kl")?,
            scalar(k_q, "k_q")?,
            scalar(damping2, "damping2")?,
            array7(inv_vmax, "inv_vmax")?,
            scalar(vmin2, "vmin2")?,
        )
        .py()?;
        let vmax = scalar(max_model_speed, "max_model_speed")?;
        let n = m.scratch_len();
        Ok(ControllerKernel {
            model: m,
            ik,
            max_speed2: vmax * vmax,
            vcap: scalar(max_cartesian_speed, "max_cartesian_speed")?,
            o_gain: scalar(orientation_gain, "orientation_gain")?,
            offsets: [offsets.0, offsets.1, offsets.2, offsets.3, offsets.4],
            scratch: Mutex::new(vec![0.0; n]),
            r_desired,
        })
    }

    /// The orientation error log(R_d Rᵀ) of the TCP rotation `rot` (3, 3) into the row's
    /// oerr (as `pinocchio.log3(R_d @ rot.T)`; needs `r_desired`).
    fn orientation(
        &self,
        row: &Bound<'_, PyArray1<f64>>,
        rot: &Bound<'_, PyArray2<f64>>,
    ) -> PyResult<()> {
        let e = self.orientation_of(rot)?;
        let oo = self.offsets[2];
        convert::with_row_mut(row, "row", oo + 3, |r| {
            r[oo..oo + 3].copy_from_slice(&e);
            Ok(())
        })
    }

    /// One step: reads q, x, oerr from `row`, writes the task velocity [s·v; k_o·oerr] and
    /// qd_ik. `jac`: the (6, 7) TCP Jacobian; `kp_rest`: k_p q_rest (7,); `s`: the soft-start
    /// factor. Returns False (and the raw DS velocity in the task's first three entries,
    /// nothing else written) when that velocity is non-finite or above max_model_speed; a model
    /// error raises as `velocity_into` does. With `rot` (the TCP rotation, (3, 3)) it first
    /// writes the orientation error log(R_d rotᵀ) into the row's oerr (as `orientation`).
    #[pyo3(signature = (row, jac, kp_rest, s, rot=None))]
    fn step(
        &self,
        row: &Bound<'_, PyArray1<f64>>,
        jac: &Bound<'_, PyArray2<f64>>,
        kp_rest: &Bound<'_, PyArray1<f64>>,
        s: f64,
        rot: Option<&Bound<'_, PyArray2<f64>>>,
    ) -> PyResult<bool> {
        use dsmotion_core::ik::StepStatus;
        let oerr = match rot {
            Some(m) => Some(self.orientation_of(m)?),
            None => None,
        };
        let mut j = [0.0; 42];
        {
            let ro = jac
                .try_readonly()
                .map_err(|_| input_error("jac", "is being written elsewhere"))?;
            let a = ro.as_array();
            if a.shape() != [6, 7] {
                return Err(input_error(
                    "jac",
                    format!("has shape {:?}, expected (6, 7)", a.shape()),
                ));
            }
            for ((r, c), v) in a.indexed_iter() {
                j[r * 7 + c] = *v;
            }
        }
        let mut kp = [0.0; 7];
        match convert::copy_point(kp_rest.as_any(), "kp_rest", &mut kp) {
            Some(r) => r?,
            None => {
                return Err(input_error(
                    "kp_rest",
                    "must be a float64 array of shape (7,)",
                ))
            }
        }
        let [oq, ox, oo, ot, oqd] = self.offsets;
        let need = [oq + 7, ox + 3, oo + 3, ot + 6, oqd + 7]
            .into_iter()
            .max()
            .unwrap_or(0);
        convert::with_row_mut(row, "row", need, |r| {
            if let Some(e) = oerr {
                r[oo..oo + 3].copy_from_slice(&e);
            }
            let x: [f64; 3] = r[ox..ox + 3].try_into().unwrap_or([0.0; 3]);
            let mut v = [0.0; 3];
            let status = self
                .with_scratch(|sc| {
                    dsmotion_core::ik::command(
                        &*self.model,
                        sc,
                        &x,
                        s,
                        self.max_speed2,
                        self.vcap,
                        &mut v,
                    )
                })
                .py()?;
            r[ot..ot + 3].copy_from_slice(&v);
            if status == StepStatus::BadVelocity {
                return Ok(false);
            }
            let mut task = [0.0; 6];
            task[..3].copy_from_slice(&v);
            for i in 0..3 {
                task[3 + i] = r[oo + i] * self.o_gain;
            }
            r[ot + 3..ot + 6].copy_from_slice(&task[3..]);
            let q: [f64; 7] = r[oq..oq + 7].try_into().unwrap_or([0.0; 7]);
            let mut out = [0.0; 7];
            self.ik.solve(&j, &q, &kp, &task, &mut out);
            r[oqd..oqd + 7].copy_from_slice(&out);
            Ok(true)
        })
    }
}

impl ControllerKernel {
    fn orientation_of(&self, rot: &Bound<'_, PyArray2<f64>>) -> PyResult<[f64; 3]> {
        let rd = self.r_desired.ok_or_else(|| {
            input_error("rot", "given, but the kernel was built without r_desired")
        })?;
        let m = matrix3(rot, "rot")?;
        convert::finite_point("rot", m.as_flattened())?;
        Ok(dsmotion_core::ik::orientation_error(&rd, &m))
    }

    fn with_scratch<R>(&self, f: impl FnOnce(&mut [f64]) -> R) -> R {
        match self.scratch.try_lock() {
            Ok(mut s) => f(&mut s),
            Err(_) => f(&mut vec![0.0; self.model.scratch_len()]),
        }
    }
}
