//! Bindings of the grasping simulator's finger contacts (`finger_contacts`,
//! `finger_contacts_mesh`).

use super::scoring::{cloud_shape, floats, Floats};
use super::{detached, input_error, slice, InputError};
use crate::contacts::{self, ContactMesh, Contacts};
use crate::real::Real;
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{Element, IntoPyArray, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// Flat `(F, 3)` finger directions as f64 (a small array: converted, not borrowed).
fn directions_of(obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let shape_err = |shape: &[usize]| {
        InputError::new_err(format!(
            "directions: expected an array of shape (F, 3), got shape {shape:?}"
        ))
    };
    let out: Vec<f64> = match floats("directions", obj)? {
        Floats::F32(a) => {
            if a.ndim() != 2 || a.shape()[1] != 3 {
                return Err(shape_err(a.shape()));
            }
            a.as_array().iter().map(|&v| v as f64).collect()
        }
        Floats::F64(a) => {
            if a.ndim() != 2 || a.shape()[1] != 3 {
                return Err(shape_err(a.shape()));
            }
            a.as_array().iter().copied().collect()
        }
    };
    Ok(out)
}

/// `(points, depth, hit)` arrays of `rows` × `fingers` contacts; `batched` keeps the batch axis.
fn contacts_tuple<'py, T: Real + Element>(
    py: Python<'py>,
    c: Contacts<T>,
    rows: usize,
    fingers: usize,
    batched: bool,
) -> PyResult<Bound<'py, PyTuple>> {
    let internal =
        |e: numpy::ndarray::ShapeError| PyRuntimeError::new_err(format!("internal error: {e}"));
    let hit: Vec<bool> = c.index.iter().map(Option::is_some).collect();
    if batched {
        let p = Array3::from_shape_vec((rows, fingers, 3), c.points).map_err(internal)?;
        let d = Array2::from_shape_vec((rows, fingers), c.depth).map_err(internal)?;
        let h = Array2::from_shape_vec((rows, fingers), hit).map_err(internal)?;
        (p.into_pyarray(py), d.into_pyarray(py), h.into_pyarray(py)).into_pyobject(py)
    } else {
        let p = Array2::from_shape_vec((fingers, 3), c.points).map_err(internal)?;
        let d = Array1::from_vec(c.depth);
        let h = Array1::from_vec(hit);
        (p.into_pyarray(py), d.into_pyarray(py), h.into_pyarray(py)).into_pyobject(py)
    }
}

fn contacts_typed<'py, T: Real + Element>(
    py: Python<'py>,
    samples: &PyReadonlyArrayDyn<'py, T>,
    directions: &[f64],
    radius: f64,
) -> PyResult<Bound<'py, PyTuple>> {
    let (shape, batched) = cloud_shape("samples", samples.shape(), true)?;
    let s = slice("samples", samples)?;
    let out = detached(py, || {
        contacts::finger_contacts(s, shape, directions, radius)
    })?
    .map_err(input_error)?;
    contacts_tuple(py, out, shape.batch, directions.len() / 3, batched)
}

/// First contact of each finger with each cloud (see `mace.scoring.finger_contacts`).
#[pyfunction]
fn finger_contacts<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyAny>,
    directions: &Bound<'py, PyAny>,
    radius: f64,
) -> PyResult<Bound<'py, PyTuple>> {
    let dirs = directions_of(directions)?;
    match floats("samples", samples)? {
        Floats::F32(s) => contacts_typed(py, &s, &dirs, radius),
        Floats::F64(s) => contacts_typed(py, &s, &dirs, radius),
    }
}

fn mesh_typed<'py, T: Real + Element>(
    py: Python<'py>,
    vertices: &PyReadonlyArrayDyn<'py, T>,
    faces: &[u32],
    directions: &[f64],
    radius: f64,
    rays: usize,
) -> PyResult<Bound<'py, PyTuple>> {
    if vertices.ndim() != 2 || vertices.shape()[1] != 3 {
        return Err(InputError::new_err(format!(
            "vertices: expected an array of shape (V, 3), got shape {:?}",
            vertices.shape()
        )));
    }
    let v = slice("vertices", vertices)?;
    let out = detached(py, || {
        let mesh = ContactMesh::new(v, faces)?;
        let c = contacts::mesh_contacts(&mesh, directions, radius, rays)?;
        Ok(Contacts {
            index: c.index,
            points: c.points.into_iter().map(T::from_f64).collect(),
            depth: c.depth.into_iter().map(T::from_f64).collect(),
        })
    })?
    .map_err(input_error)?;
    contacts_tuple(py, out, 1, directions.len() / 3, false)
}

/// First contact of each disc finger with a triangle mesh (see
/// `mace.scoring.finger_contacts_mesh`).
#[pyfunction]
fn finger_contacts_mesh<'py>(
    py: Python<'py>,
    vertices: &Bound<'py, PyAny>,
    faces: &Bound<'py, PyAny>,
    directions: &Bound<'py, PyAny>,
    radius: f64,
    rays: i64,
) -> PyResult<Bound<'py, PyTuple>> {
    if rays < 1 {
        return Err(InputError::new_err(format!(
            "rays: must be ≥ 1, got {rays}"
        )));
    }
    let rays = usize::try_from(rays).unwrap_or(usize::MAX);
    let f = faces
        .extract::<PyReadonlyArrayDyn<'py, u32>>()
        .map_err(|_| InputError::new_err("faces: expected a uint32 numpy array of shape (T, 3)"))?;
    if f.ndim() != 2 || f.shape()[1] != 3 {
        return Err(InputError::new_err(format!(
            "faces: expected an array of shape (T, 3), got shape {:?}",
            f.shape()
        )));
    }
    let f = slice("faces", &f)?;
    let dirs = directions_of(directions)?;
    match floats("vertices", vertices)? {
        Floats::F32(v) => mesh_typed(py, &v, f, &dirs, radius, rays),
        Floats::F64(v) => mesh_typed(py, &v, f, &dirs, radius, rays),
    }
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(finger_contacts, m)?)?;
    m.add_function(wrap_pyfunction!(finger_contacts_mesh, m)?)?;
    Ok(())
}
