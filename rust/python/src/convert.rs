//! Array conversion and error mapping: the only places where Python values meet core types.

use dsmotion_core::CoreError;
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyAnyMethods, PyBool, PyDict, PyList, PyString};

pyo3::import_exception!(dsmotion.errors, InvalidParameterError);
pyo3::import_exception!(dsmotion.errors, InvalidInputError);
pyo3::import_exception!(dsmotion.errors, ModelFileError);
pyo3::import_exception!(dsmotion.errors, ConvergenceError);

/// One Python exception class per core error kind.
pub fn to_py(e: CoreError) -> PyErr {
    let msg = e.to_string();
    match e {
        CoreError::InvalidParameter { .. } => InvalidParameterError::new_err(msg),
        CoreError::InvalidInput { .. } => InvalidInputError::new_err(msg),
        CoreError::ModelFile { .. } => ModelFileError::new_err(msg),
        CoreError::Convergence { .. } => ConvergenceError::new_err(msg),
    }
}

pub trait IntoPyResult<T> {
    fn py(self) -> PyResult<T>;
}
impl<T> IntoPyResult<T> for Result<T, CoreError> {
    #[inline]
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// Which error class bad array arguments raise: parameters at construction, inputs at call time.
#[derive(Clone, Copy)]
pub enum Role {
    Parameter,
    Input,
}

fn fail(role: Role, name: &str, reason: String) -> PyErr {
    match role {
        Role::Parameter => {
            InvalidParameterError::new_err(format!("invalid parameter `{name}`: {reason}"))
        }
        Role::Input => InvalidInputError::new_err(format!("invalid input `{name}`: {reason}")),
    }
}

/// A float64 array with its shape, from anything NumPy can turn into an array of real numbers.
/// Booleans, complex numbers, strings and objects are rejected rather than coerced.
pub fn array_f64<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    role: Role,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        return Ok(a.clone());
    }
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj,))
        .map_err(|e| fail(role, name, format!("cannot be converted to an array ({e})")))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "f" | "i" | "u") {
        let dtype = arr.getattr("dtype")?.str()?.to_string();
        return Err(fail(
            role,
            name,
            format!("has dtype {dtype}; expected real numbers (float64)"),
        ));
    }
    let arr = arr.call_method1("astype", ("float64",))?;
    Ok(arr.cast_into::<PyArrayDyn<f64>>()?)
}

/// Data (row-major) and shape of an array argument, checking its number of dimensions.
pub fn array_data(
    obj: &Bound<'_, PyAny>,
    name: &str,
    ndim: usize,
    role: Role,
) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let a = array_f64(obj, name, role)?;
    if a.ndim() != ndim {
        return Err(fail(
            role,
            name,
            format!(
                "has {} dimension(s) (shape {:?}), expected {ndim}",
                a.ndim(),
                a.shape()
            ),
        ));
    }
    let shape = a.shape().to_vec();
    let ro = a.try_readonly().map_err(|_| {
        fail(
            role,
            name,
            "is being written by another call (its memory is borrowed mutably)".into(),
        )
    })?;
    let data: Vec<f64> = match ro.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => ro.as_array().iter().cloned().collect(),
    };
    Ok((shape, data))
}

pub fn vec1(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    Ok(array_data(obj, name, 1, Role::Parameter)?.1)
}

pub fn vec2(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Vec<f64>>> {
    let (shape, data) = array_data(obj, name, 2, Role::Parameter)?;
    let cols = shape[1];
    Ok((0..shape[0])
        .map(|i| data[i * cols..(i + 1) * cols].to_vec())
        .collect())
}

pub fn vec3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Vec<Vec<f64>>>> {
    let (shape, data) = array_data(obj, name, 3, Role::Parameter)?;
    let (b, r, c) = (shape[0], shape[1], shape[2]);
    Ok((0..b)
        .map(|k| {
            (0..r)
                .map(|i| data[(k * r + i) * c..(k * r + i + 1) * c].to_vec())
                .collect()
        })
        .collect())
}

pub fn scalar(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<f64> {
    if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(fail(
            Role::Parameter,
            name,
            "is a bool; expected a real number".into(),
        ));
    }
    obj.extract::<f64>().map_err(|_| {
        fail(
            Role::Parameter,
            name,
            format!(
                "is {}; expected a real number",
                obj.repr().map(|r| r.to_string()).unwrap_or_default()
            ),
        )
    })
}

/// Call `f` with a contiguous `&[f64]` view of a 1-D point of length `d`, without copying when
/// the argument already is a contiguous float64 array. A float64 array argument stays borrowed
/// (read-only) while `f` runs, so `f` can detect an output array that shares its memory (NumPy's
/// borrow checker refuses the conflicting read-write borrow).
#[inline]
pub fn with_point<R>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    d: usize,
    f: impl FnOnce(&[f64]) -> PyResult<R>,
) -> PyResult<R> {
    if let Ok(a) = obj.cast::<PyArray1<f64>>() {
        let ro = a.try_readonly().map_err(|_| {
            fail(
                Role::Input,
                name,
                "is being written by another call (its memory is borrowed mutably)".into(),
            )
        })?;
        let copy: Vec<f64>;
        let s = match ro.as_slice() {
            Ok(s) => s,
            Err(_) => {
                copy = ro.as_array().iter().cloned().collect();
                &copy
            }
        };
        if s.len() != d {
            return Err(fail(
                Role::Input,
                name,
                format!("has length {}, expected {d}", s.len()),
            ));
        }
        return f(s);
    }
    let (shape, data) = array_data(obj, name, 1, Role::Input)?;
    if shape[0] != d {
        return Err(fail(
            Role::Input,
            name,
            format!("has length {}, expected {d}", shape[0]),
        ));
    }
    f(&data)
}

/// The fast path of a point argument: a 1-D float64 NumPy array (any strides) is copied into
/// `buf` (length `d`) element by element under the GIL, with no NumPy borrow taken (the copy is
/// the whole use of the argument, so nothing can alias it afterwards). `None` when `obj` is not
/// a 1-D float64 array (the caller then takes the general path, [`with_point`]); `Some(Err)`
/// when it has the wrong length or a non-finite entry is not the caller's concern here.
#[inline]
pub fn copy_point(obj: &Bound<'_, PyAny>, name: &str, buf: &mut [f64]) -> Option<PyResult<()>> {
    let a = obj.cast::<PyArray1<f64>>().ok()?;
    let d = buf.len();
    let n = a.len();
    if n != d {
        return Some(Err(fail(
            Role::Input,
            name,
            format!("has length {n}, expected {d}"),
        )));
    }
    for (i, b) in buf.iter_mut().enumerate() {
        match a.get_owned([i]) {
            Some(v) => *b = v,
            None => return None,
        }
    }
    Some(Ok(()))
}

/// `f` on the contiguous data of the 1-D float64 array `row` (named `name` in errors), borrowed
/// for writing, after checking it holds at least `need` values (the loop's preallocated row
/// buffers: `ControllerKernel`, `RobotSideKernel`).
pub fn with_row_mut<R>(
    row: &Bound<'_, PyArray1<f64>>,
    name: &str,
    need: usize,
    f: impl FnOnce(&mut [f64]) -> PyResult<R>,
) -> PyResult<R> {
    let mut rw = row
        .try_readwrite()
        .map_err(|_| input_error(name, "is borrowed elsewhere"))?;
    let r = rw
        .as_slice_mut()
        .map_err(|_| input_error(name, "must be contiguous"))?;
    if r.len() < need {
        return Err(input_error(
            name,
            format!("has length {}, needs {need}", r.len()),
        ));
    }
    f(r)
}

/// Byte range `[start, end)` spanned by a 1-D array's elements (for the aliasing check of an
/// output argument; only the addresses are compared, nothing is read through them).
pub fn byte_span(a: &Bound<'_, PyArray1<f64>>) -> (usize, usize) {
    let start = a.data() as usize;
    let n = a.len();
    if n == 0 {
        return (start, start);
    }
    let stride = a.strides()[0];
    let last = start.wrapping_add_signed(stride * (n as isize - 1));
    let (lo, hi) = if last < start {
        (last, start)
    } else {
        (start, last)
    };
    (lo, hi + std::mem::size_of::<f64>())
}

/// A batch of points as contiguous row-major data, checking shape `(n, d)`.
pub fn batch_data(obj: &Bound<'_, PyAny>, name: &str, d: usize) -> PyResult<(usize, Vec<f64>)> {
    let (shape, data) = array_data(obj, name, 2, Role::Input)?;
    if shape[1] != d {
        return Err(fail(
            Role::Input,
            name,
            format!("has shape {shape:?}, expected (n, {d})"),
        ));
    }
    if shape[0] == 0 {
        return Err(fail(
            Role::Input,
            name,
            "is empty (shape (0, d)); pass at least one point".into(),
        ));
    }
    Ok((shape[0], data))
}

pub fn input_error(name: &str, reason: impl Into<String>) -> PyErr {
    fail(Role::Input, name, reason.into())
}

pub fn param_error(name: &str, reason: impl Into<String>) -> PyErr {
    fail(Role::Parameter, name, reason.into())
}

/// `Err(InvalidInputError)` naming `name` and the first entry of the point `x` that is NaN or
/// ±inf: the one finiteness check of every query point the bindings evaluate outside the core.
pub fn finite_point(name: &str, x: &[f64]) -> PyResult<()> {
    match x.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(input_error(
            name,
            format!("entry {i} is {} (must be finite)", x[i]),
        )),
    }
}

/// [`finite_point`] for every row of a row-major batch of width `d`: the error names the row,
/// `xs[i]`.
pub fn finite_rows(name: &str, data: &[f64], d: usize) -> PyResult<()> {
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(input_error(
            &format!("{name}[{}]", i / d),
            format!("entry {} is {} (must be finite)", i % d, data[i]),
        )),
    }
}

/// A scalar argument that must be finite (InvalidInputError naming `name` otherwise).
pub fn finite_scalar(name: &str, v: f64) -> PyResult<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(input_error(name, format!("is {v} (must be finite)")))
    }
}

/// [`with_point`] that also rejects a non-finite entry ([`finite_point`]) before calling `f`.
#[inline]
pub fn with_finite_point<R>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    d: usize,
    f: impl FnOnce(&[f64]) -> PyResult<R>,
) -> PyResult<R> {
    with_point(obj, name, d, |x| {
        finite_point(name, x)?;
        f(x)
    })
}

/// A float64 array of shape `(rows.len(), cols)` from row vectors (all of length `cols`).
pub fn array2<'py>(
    py: Python<'py>,
    rows: &[Vec<f64>],
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    PyArray1::from_vec(py, flat).reshape([rows.len(), cols])
}

/// A float64 array of shape `(blocks.len(), rows, cols)` from a list of `rows x cols` matrices.
pub fn array3<'py>(
    py: Python<'py>,
    blocks: &[Vec<Vec<f64>>],
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let flat: Vec<f64> = blocks.iter().flatten().flatten().copied().collect();
    PyArray1::from_vec(py, flat).reshape([blocks.len(), rows, cols])
}

/// A JSON value as the Python object `json.loads` would give for its text (dict, list, str,
/// int, float, bool, None), built directly rather than through a JSON string.
pub fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else if let Some(u) = n.as_u64() {
                u.into_pyobject(py)?.into_any()
            } else {
                // Every other serde_json number is an f64 (no arbitrary precision).
                let f = n
                    .as_f64()
                    .ok_or_else(|| input_error("metadata", format!("number {n} is not a float")))?;
                f.into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(json_to_py(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, item) in map {
                dict.set_item(k, json_to_py(py, item)?)?;
            }
            dict.into_any()
        }
    })
}

/// `Err(InvalidInputError)` naming `name` when a computed result is not finite (an overflow at
/// this input), so no binding returns NaN or inf silently.
pub fn finite_result(name: &str, what: &str, v: &[f64]) -> PyResult<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(input_error(
            name,
            format!("{what} overflows at this point (a non-finite result)"),
        ))
    }
}

fn repr(obj: &Bound<'_, PyAny>) -> String {
    obj.repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// A non-negative integer argument (a Python int or NumPy integer; not a bool, not a float).
pub fn count(obj: &Bound<'_, PyAny>, name: &str, role: Role) -> PyResult<usize> {
    if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(fail(
            role,
            name,
            "is a bool; expected a non-negative integer".into(),
        ));
    }
    match obj.extract::<i128>() {
        Ok(v) if v >= 0 && v <= usize::MAX as i128 => Ok(v as usize),
        Ok(v) if v < 0 => Err(fail(
            role,
            name,
            format!("is {v}; expected a non-negative integer"),
        )),
        Ok(v) => Err(fail(role, name, format!("is {v}, too large"))),
        Err(_) => Err(fail(
            role,
            name,
            format!("is {}; expected a non-negative integer", repr(obj)),
        )),
    }
}

/// A real-number keyword argument with a default.
pub fn scalar_or(obj: Option<&Bound<'_, PyAny>>, name: &str, default: f64) -> PyResult<f64> {
    match obj {
        None => Ok(default),
        Some(o) => scalar(o, name),
    }
}

/// A bool argument (Python or NumPy bool).
pub fn flag(obj: Option<&Bound<'_, PyAny>>, name: &str, default: bool) -> PyResult<bool> {
    match obj {
        None => Ok(default),
        Some(o) => o.extract::<bool>().map_err(|_| {
            fail(
                Role::Input,
                name,
                format!("is {}; expected True or False", repr(o)),
            )
        }),
    }
}

/// A string argument.
pub fn text(obj: &Bound<'_, PyAny>, name: &str, role: Role) -> PyResult<String> {
    obj.extract::<String>()
        .map_err(|_| fail(role, name, format!("is {}; expected a string", repr(obj))))
}

/// A file-system path argument (str or os.PathLike).
pub fn path(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<std::path::PathBuf> {
    obj.extract::<std::path::PathBuf>().map_err(|_| {
        fail(
            Role::Input,
            name,
            format!("is {}; expected a str or os.PathLike path", repr(obj)),
        )
    })
}
