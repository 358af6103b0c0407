//! Bindings of the point-cloud scorers (`chamfer_k`, `knn`).

use super::{detached, input_error, slice, InputError};
use crate::chamfer::{self, ChamferOptions};
use crate::knn::{self as core_knn, CloudShape};
use crate::real::Real;
use crate::simd::{self, Simd};
use numpy::ndarray::Array3;
use numpy::{Element, IntoPyArray, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

/// A borrowed float array of either dtype.
pub(super) enum Floats<'py> {
    F32(PyReadonlyArrayDyn<'py, f32>),
    F64(PyReadonlyArrayDyn<'py, f64>),
}

pub(super) fn floats<'py>(arg: &'static str, obj: &Bound<'py, PyAny>) -> PyResult<Floats<'py>> {
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, f32>>() {
        return Ok(Floats::F32(a));
    }
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, f64>>() {
        return Ok(Floats::F64(a));
    }
    Err(InputError::new_err(format!(
        "{arg}: expected a float32 or float64 numpy array, got {}",
        obj.get_type().name()?
    )))
}

/// (batch, points) of a `(B, N, 3)` array (or `(N, 3)` when `allow_single`).
pub(super) fn cloud_shape(
    arg: &'static str,
    shape: &[usize],
    allow_single: bool,
) -> PyResult<(CloudShape, bool)> {
    match shape {
        [b, n, 3] => Ok((CloudShape::new(*b, *n), true)),
        [n, 3] if allow_single => Ok((CloudShape::new(1, *n), false)),
        _ => Err(InputError::new_err(format!(
            "{arg}: expected an array of shape {} with last dimension 3, got shape {shape:?}",
            if allow_single {
                "(B, N, 3) or (N, 3)"
            } else {
                "(B, N, 3)"
            }
        ))),
    }
}

fn chamfer_typed<'py, T: Real + Element>(
    py: Python<'py>,
    samples: &PyReadonlyArrayDyn<'py, T>,
    target: &PyReadonlyArrayDyn<'py, T>,
    mask: Option<&PyReadonlyArrayDyn<'py, bool>>,
    opts: ChamferOptions,
) -> PyResult<Bound<'py, PyAny>> {
    let (shape, _) = cloud_shape("samples", samples.shape(), false)?;
    let (tshape, batched) = cloud_shape("target", target.shape(), true)?;
    if batched && tshape.batch != shape.batch {
        return Err(InputError::new_err(format!(
            "target: a batch of targets must have one cloud per sample ({}), got {}",
            shape.batch, tshape.batch
        )));
    }
    let s = slice("samples", samples)?;
    let t = slice("target", target)?;
    let m = match mask {
        Some(m) => {
            if m.shape() != [shape.batch, shape.points] {
                return Err(InputError::new_err(format!(
                    "sample_mask: expected a bool array of shape ({}, {}) matching samples, got {:?}",
                    shape.batch,
                    shape.points,
                    m.shape()
                )));
            }
            Some(slice("sample_mask", m)?)
        }
        None => None,
    };
    let out = detached(py, || {
        chamfer::chamfer_k(s, shape, t, tshape.points, batched, m, opts)
            .map(|v| v.into_iter().map(T::from_f64).collect::<Vec<T>>())
    })?
    .map_err(input_error)?;
    Ok(out.into_pyarray(py).into_any())
}

/// k-wise Chamfer distance of a batch of clouds against a target (see `mace.scoring`).
#[pyfunction]
#[pyo3(signature = (samples, target, k, one_sided, sample_mask=None))]
fn chamfer_k<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyAny>,
    target: &Bound<'py, PyAny>,
    k: i64,
    one_sided: bool,
    sample_mask: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let mask = match sample_mask {
        Some(m) => Some(m.extract::<PyReadonlyArrayDyn<'py, bool>>().map_err(|_| {
            InputError::new_err("sample_mask: expected a bool numpy array of shape (B, N)")
        })?),
        None => None,
    };
    let opts = ChamferOptions::new(k, one_sided);
    match (floats("samples", samples)?, floats("target", target)?) {
        (Floats::F32(s), Floats::F32(t)) => chamfer_typed(py, &s, &t, mask.as_ref(), opts),
        (Floats::F64(s), Floats::F64(t)) => chamfer_typed(py, &s, &t, mask.as_ref(), opts),
        _ => Err(InputError::new_err(
            "target: must have the same dtype as samples (float32 or float64)",
        )),
    }
}

fn knn_typed<'py, T: Real + Element>(
    py: Python<'py>,
    query: &PyReadonlyArrayDyn<'py, T>,
    reference: &PyReadonlyArrayDyn<'py, T>,
    k: i64,
) -> PyResult<Bound<'py, PyAny>> {
    let (qshape, _) = cloud_shape("query", query.shape(), false)?;
    let (rshape, batched) = cloud_shape("reference", reference.shape(), true)?;
    if batched && rshape.batch != qshape.batch {
        return Err(InputError::new_err(format!(
            "reference: a batch of references must have one cloud per query cloud ({}), got {}",
            qshape.batch, rshape.batch
        )));
    }
    let q = slice("query", query)?;
    let r = slice("reference", reference)?;
    let out = detached(py, || {
        core_knn::knn(q, qshape, r, rshape.points, batched, k)
    })?
    .map_err(input_error)?;
    let k = k as usize;
    let arr = Array3::from_shape_vec((qshape.batch, qshape.points, k), out)
        .map_err(|e| PyRuntimeError::new_err(format!("internal error: {e}")))?;
    Ok(arr.into_pyarray(py).into_any())
}

/// Indices of the k nearest reference points of every query point (see `mace.scoring`).
#[pyfunction]
fn knn<'py>(
    py: Python<'py>,
    query: &Bound<'py, PyAny>,
    reference: &Bound<'py, PyAny>,
    k: i64,
) -> PyResult<Bound<'py, PyAny>> {
    match (floats("query", query)?, floats("reference", reference)?) {
        (Floats::F32(q), Floats::F32(r)) => knn_typed(py, &q, &r, k),
        (Floats::F64(q), Floats::F64(r)) => knn_typed(py, &q, &r, k),
        _ => Err(InputError::new_err(
            "reference: must have the same dtype as query (float32 or float64)",
        )),
    }
}

/// The SIMD level the kernels dispatch to on this CPU ("avx512", "avx2" or "baseline").
#[pyfunction]
fn simd_level() -> &'static str {
    match simd::simd_level() {
        Simd::Avx512 => "avx512",
        Simd::Avx2 => "avx2",
        Simd::Baseline => "baseline",
    }
}

/// Number of threads of the kernels' thread pool.
#[pyfunction]
fn num_threads() -> usize {
    crate::threads::num_threads()
}

/// Sets the number of threads of the kernels' thread pool (0: one per CPU, rayon's default).
#[pyfunction]
fn set_num_threads(n: usize) -> PyResult<()> {
    crate::threads::set_num_threads(n).map_err(input_error)
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(chamfer_k, m)?)?;
    m.add_function(wrap_pyfunction!(knn, m)?)?;
    m.add_function(wrap_pyfunction!(simd_level, m)?)?;
    m.add_function(wrap_pyfunction!(num_threads, m)?)?;
    m.add_function(wrap_pyfunction!(set_num_threads, m)?)?;
    Ok(())
}
