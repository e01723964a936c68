//! Conversions between Python objects and psearch's TOML, JSON and arrays.

use numpy::{PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use psearch::nalgebra::{DMatrix, DVector};
use psearch::serde_json;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crate::errors::raise;

/// A Python value as a TOML value: bool, int, float, str, lists and tuples
/// (numpy arrays via `tolist()`), dicts with str keys; numpy scalars through
/// `item()`. `at` names the key in errors.
pub fn to_toml(v: &Bound<'_, PyAny>, at: &str) -> PyResult<toml::Value> {
    let py = v.py();
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return v.extract::<i64>().map(toml::Value::Integer).map_err(|_| {
            raise(
                py,
                "ConfigError",
                &format!("{at}: the integer {v} does not fit a TOML integer (signed 64-bit)"),
                Some(at),
            )
        });
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, val) in d.iter() {
            let k: String = k.extract().map_err(|_| {
                raise(
                    py,
                    "ConfigError",
                    &format!("{at}: table keys must be strings, got {k:?}"),
                    Some(at),
                )
            })?;
            let inner = if at.is_empty() {
                k.clone()
            } else {
                format!("{at}.{k}")
            };
            if val.is_none() {
                continue; // None: the key is absent (its default applies)
            }
            t.insert(k, to_toml(&val, &inner)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, item) in v.try_iter()?.enumerate() {
            out.push(to_toml(&item?, &format!("{at}[{i}]"))?);
        }
        return Ok(toml::Value::Array(out));
    }
    if v.hasattr("tolist")? {
        return to_toml(&v.call_method0("tolist")?, at);
    }
    if v.hasattr("__fspath__")? {
        let p = v.call_method0("__fspath__")?;
        return to_toml(&p, at);
    }
    Err(raise(
        py,
        "ConfigError",
        &format!(
            "{at}: a {} cannot be a config value (use bool, int, float, str, list or dict)",
            v.get_type().name()?
        ),
        Some(at),
    ))
}

/// A JSON value as a Python object (dicts, lists, floats, ints, str, None).
pub fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        serde_json::Value::Null => py.None().into_bound(py),
        serde_json::Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        serde_json::Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(u)) => u.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        serde_json::Value::String(s) => PyString::new(py, s).into_any(),
        serde_json::Value::Array(a) => {
            let items: PyResult<Vec<_>> = a.iter().map(|x| json_to_py(py, x)).collect();
            PyList::new(py, items?)?.into_any()
        }
        serde_json::Value::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A Python object as JSON (through `json.dumps`, so anything `json` can
/// write; numpy arrays via `tolist()` first). `what` names it in errors.
pub fn py_to_json(v: &Bound<'_, PyAny>, what: &str) -> PyResult<serde_json::Value> {
    let py = v.py();
    let v = if v.hasattr("tolist")? {
        v.call_method0("tolist")?
    } else {
        v.clone()
    };
    let text: String = py
        .import("json")?
        .call_method1("dumps", (v,))
        .map_err(|e| PyTypeError::new_err(format!("{what} is not JSON-serializable: {e}")))?
        .extract()?;
    serde_json::from_str(&text).map_err(|e| PyValueError::new_err(format!("{what}: {e}")))
}

/// `v` as a float64 array: as it is when it already is one, else through
/// `numpy.asarray`; `kind` ("an array", "a 2-D array") names what `what`
/// should have been when it cannot be converted (a `DimensionError`).
fn float_array<'py>(
    v: &Bound<'py, PyAny>,
    what: &str,
    kind: &str,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if let Ok(a) = v.cast::<PyArrayDyn<f64>>() {
        return Ok(a.clone());
    }
    let py = v.py();
    let np = py.import("numpy")?;
    let converted = np.call_method1("asarray", (v, "float64")).map_err(|e| {
        raise(
            py,
            "DimensionError",
            &format!(
                "{what}: expected {kind} of floats, got {}: {e}",
                type_name(v)
            ),
            None,
        )
    })?;
    Ok(converted.cast_into::<PyArrayDyn<f64>>()?)
}

/// The `DimensionError` for `what` given an array of the wrong shape.
fn shape_error(py: Python<'_>, what: &str, expected: &str, shape: &[usize]) -> PyErr {
    raise(
        py,
        "DimensionError",
        &format!(
            "{what}: expected {expected}, got an array of shape {}",
            shape_text(shape)
        ),
        None,
    )
}

/// A 1-D float64 array of exactly `len` entries from any array-like (a
/// numpy array of another dtype or a list is converted); a wrong shape is a
/// `DimensionError` naming `what`, the shape expected and the one given.
pub fn vector(v: &Bound<'_, PyAny>, len: Option<usize>, what: &str) -> PyResult<Vec<f64>> {
    let arr = float_array(v, what, "an array")?;
    let shape = arr.shape().to_vec();
    if shape.len() != 1 || len.is_some_and(|n| shape[0] != n) {
        let expected = match len {
            Some(n) => format!("shape ({n},)"),
            None => "a 1-D array".into(),
        };
        return Err(shape_error(v.py(), what, &expected, &shape));
    }
    let ro = arr.readonly();
    Ok(match ro.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => ro.as_array().iter().copied().collect(),
    })
}

/// A 2-D float64 array (rows x cols) from any array-like, as a matrix;
/// `cols` fixes the number of columns when given.
pub fn matrix(v: &Bound<'_, PyAny>, cols: Option<usize>, what: &str) -> PyResult<DMatrix<f64>> {
    let arr = float_array(v, what, "a 2-D array")?;
    let shape = arr.shape().to_vec();
    if shape.len() != 2 || cols.is_some_and(|c| shape[1] != c) {
        let expected = match cols {
            Some(c) => format!("shape (n, {c})"),
            None => "a 2-D array".into(),
        };
        return Err(shape_error(v.py(), what, &expected, &shape));
    }
    let ro = arr.readonly();
    let a = ro.as_array();
    Ok(DMatrix::from_fn(shape[0], shape[1], |i, j| a[[i, j]]))
}

fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// `(3, 2)` as Python prints a shape.
pub fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A vector as a new 1-D numpy array.
pub fn array1<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// A matrix as a new 2-D numpy array of the same shape, in Fortran
/// (column-major) order like the matrix, so it is one copy of its memory.
pub fn array2<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    let out = PyArray2::<f64>::zeros(py, [m.nrows(), m.ncols()], true);
    // SAFETY: `out` was just created here and is not shared yet.
    unsafe { out.as_slice_mut() }
        .expect("a new array is contiguous")
        .copy_from_slice(m.as_slice());
    out
}

/// A numpy vector from a DVector.
pub fn dvector<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}
