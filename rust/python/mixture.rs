//! Bindings of the autoregressive mixture MLPs (`ar_mixture_sample`, `ar_mixture_log_prob`,
//! `ar_mixture_log_prob_grad`), used by `mace.models.AutoregressiveIK`. The weights are
//! borrowed zero-copy from the model's float32 parameters (numpy views of the torch
//! tensors) on every call.

use super::{detached, input_error, internal, rows, slice, InputError};
use crate::mixture::{ArMixture, Cond, Tape};
use numpy::ndarray::{Array1, Array2};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyReadonlyArrayDyn, PyReadwriteArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

fn slices<'a>(arrays: &'a [PyReadonlyArray3<'_, f32>], what: &str) -> PyResult<Vec<&'a [f32]>> {
    arrays
        .iter()
        .map(|a| {
            a.as_slice()
                .map_err(|_| InputError::new_err(format!("{what}: must be C-contiguous")))
        })
        .collect()
}

/// One model's arrays, borrowed: the tuple `(weights, biases, min_std, mean_range,
/// components)` that `AutoregressiveIK._native_args()` packs — `weights[k]`
/// `(dof, fan_in, fan_out)`, `biases[k]` `(dof, 1, fan_out)`, `min_std` `(dof,)`, float32.
#[derive(FromPyObject)]
struct Model<'py>(
    Vec<PyReadonlyArray3<'py, f32>>,
    Vec<PyReadonlyArray3<'py, f32>>,
    PyReadonlyArray1<'py, f32>,
    f32,
    usize,
);

impl Model<'_> {
    /// Layer sizes `[fan_in_0, fan_out_0, fan_out_1, …]` after checking the shapes.
    fn sizes(&self) -> PyResult<Vec<usize>> {
        let dof = self.2.len();
        let mut sizes = Vec::with_capacity(self.0.len() + 1);
        for (k, (w, b)) in self.0.iter().zip(&self.1).enumerate() {
            let (ws, bs) = (w.shape(), b.shape());
            if ws[0] != dof || bs != [dof, 1, ws[2]] || k > 0 && ws[1] != sizes[k] {
                return Err(InputError::new_err(format!(
                    "weights: layer {k}: shapes {ws:?} and {bs:?} do not fit ({dof} nets)"
                )));
            }
            if k == 0 {
                sizes.push(ws[1]);
            }
            sizes.push(ws[2]);
        }
        Ok(sizes)
    }

    /// The core's view of the model and the condition `cond` for `n` rows.
    fn view<'s>(
        &'s self,
        cond: &'s PyReadonlyArrayDyn<'_, f32>,
        n: usize,
    ) -> PyResult<(ArMixture<'s>, Cond<'s>)> {
        let (c, cond_dim) = cond_of(cond, n)?;
        Ok((self.core(cond_dim)?, c))
    }

    /// The core's view of the model with a condition of `cond_dim` numbers.
    fn core(&self, cond_dim: usize) -> PyResult<ArMixture<'_>> {
        ArMixture::new(
            self.sizes()?,
            slices(&self.0, "weights")?,
            slices(&self.1, "biases")?,
            cond_dim,
            self.4,
            self.3,
            slice("min_std", &self.2)?,
        )
        .map_err(input_error)
    }
}

fn cond_of<'a>(cond: &'a PyReadonlyArrayDyn<'_, f32>, n: usize) -> PyResult<(Cond<'a>, usize)> {
    let c = cond
        .as_slice()
        .map_err(|_| InputError::new_err("cond: must be C-contiguous"))?;
    match cond.shape() {
        [d] => Ok((Cond::Shared(c), *d)),
        [r, d] if *r == n => Ok((Cond::PerRow(c), *d)),
        s => Err(InputError::new_err(format!(
            "cond: expected shape (cond_dim,) or ({n}, cond_dim), got {s:?}"
        ))),
    }
}

/// Normalised joints `u (n, dof)` drawn from the autoregressive mixture `model`,
/// conditioned on `cond` (`(cond_dim,)` for all rows or `(n, cond_dim)`), with the uniforms
/// `pick` and normals `eps` (`(n, dof)` each).
#[pyfunction]
fn ar_mixture_sample<'py>(
    py: Python<'py>,
    model: Model<'py>,
    cond: PyReadonlyArrayDyn<'py, f32>,
    pick: PyReadonlyArray2<'py, f32>,
    eps: PyReadonlyArray2<'py, f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let n = pick.shape()[0];
    let (m, c) = model.view(&cond, n)?;
    let dof = m.dof();
    let (p, e) = (
        rows("pick", &pick, None, dof)?,
        rows("eps", &eps, Some(n), dof)?,
    );
    let u = detached(py, || {
        let mut u = vec![0.0f32; n * dof];
        m.sample(c, p, e, &mut u).map(|_| u)
    })?
    .map_err(input_error)?;
    Ok(Array2::from_shape_vec((n, dof), u)
        .map_err(internal)?
        .into_pyarray(py))
}

/// Per-row mixture log-likelihood `(n,)` of normalised joints `u (n, dof)` (no Jacobian).
#[pyfunction]
fn ar_mixture_log_prob<'py>(
    py: Python<'py>,
    model: Model<'py>,
    cond: PyReadonlyArrayDyn<'py, f32>,
    u: PyReadonlyArray2<'py, f32>,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let n = u.shape()[0];
    let (m, c) = model.view(&cond, n)?;
    let us = rows("u", &u, None, m.dof())?;
    let lp = detached(py, || {
        let mut lp = vec![0.0f32; n];
        m.log_prob(c, us, &mut lp).map(|_| lp)
    })?
    .map_err(input_error)?;
    Ok(Array1::from_vec(lp).into_pyarray(py))
}

fn mut_slices<'a>(a: &'a mut [PyReadwriteArray3<'_, f32>]) -> PyResult<Vec<&'a mut [f32]>> {
    a.iter_mut()
        .map(|x| {
            x.as_slice_mut()
                .map_err(|_| InputError::new_err("grad_weights: must be C-contiguous"))
        })
        .collect()
}

/// `g` as a slice of `n` entries and the gradient arrays as slices, after checking that
/// they have the shapes of the model's weights and biases.
fn grad_args<'a, 'py>(
    model: &Model<'py>,
    g: &'a PyReadonlyArray1<'py, f32>,
    n: usize,
    grad_weights: &'a mut [PyReadwriteArray3<'py, f32>],
    grad_biases: &'a mut [PyReadwriteArray3<'py, f32>],
) -> PyResult<GradArgs<'a>> {
    let gs = slice("g", g)?;
    if gs.len() != n {
        return Err(InputError::new_err(format!(
            "g: expected {n} entries, got {}",
            gs.len()
        )));
    }
    let same = |a: &[PyReadwriteArray3<'py, f32>], w: &[PyReadonlyArray3<'py, f32>]| {
        a.len() == w.len() && a.iter().zip(w).all(|(x, y)| x.shape() == y.shape())
    };
    if !same(grad_weights, &model.0) || !same(grad_biases, &model.1) {
        return Err(InputError::new_err(
            "grad_weights: expected arrays of the shapes of the weights and biases",
        ));
    }
    Ok((gs, mut_slices(grad_weights)?, mut_slices(grad_biases)?))
}

/// `(g, weight gradients, bias gradients)` as the kernels take them.
type GradArgs<'a> = (&'a [f32], Vec<&'a mut [f32]>, Vec<&'a mut [f32]>);

/// The log-likelihood as `ar_mixture_log_prob`, returned, and the gradient of
/// `Σ_r g_r · lp_r` with respect to every weight and bias, written into `grad_weights[k]` /
/// `grad_biases[k]` (float32 arrays of the weights' shapes, every entry overwritten): the
/// forward and backward passes in one call.
#[pyfunction]
fn ar_mixture_log_prob_grad<'py>(
    py: Python<'py>,
    model: Model<'py>,
    cond: PyReadonlyArrayDyn<'py, f32>,
    u: PyReadonlyArray2<'py, f32>,
    g: PyReadonlyArray1<'py, f32>,
    mut grad_weights: Vec<PyReadwriteArray3<'py, f32>>,
    mut grad_biases: Vec<PyReadwriteArray3<'py, f32>>,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let n = u.shape()[0];
    let (m, c) = model.view(&cond, n)?;
    let us = rows("u", &u, None, m.dof())?;
    let (gs, gw, gb) = grad_args(&model, &g, n, &mut grad_weights, &mut grad_biases)?;
    let lp = detached(py, || m.log_prob_backward(c, us, gs, gw, gb))?.map_err(input_error)?;
    Ok(Array1::from_vec(lp).into_pyarray(py))
}

/// The activations `ar_mixture_log_prob_tape` keeps for `ar_mixture_backward`.
#[pyclass(module = "mace._core", frozen)]
pub struct ArMixtureTape {
    tape: Tape,
}

/// `(lp (n,), tape)`: the log-likelihood as `ar_mixture_log_prob` (nets in parallel) and the
/// activations its gradient needs.
#[pyfunction]
fn ar_mixture_log_prob_tape<'py>(
    py: Python<'py>,
    model: Model<'py>,
    cond: PyReadonlyArrayDyn<'py, f32>,
    u: PyReadonlyArray2<'py, f32>,
) -> PyResult<(Bound<'py, PyArray1<f32>>, ArMixtureTape)> {
    let n = u.shape()[0];
    let (m, c) = model.view(&cond, n)?;
    let us = rows("u", &u, None, m.dof())?;
    let (lp, tape) = detached(py, || m.forward_tape(c, us))?.map_err(input_error)?;
    Ok((
        Array1::from_vec(lp).into_pyarray(py),
        ArMixtureTape { tape },
    ))
}

/// The gradient of `Σ_r g_r · lp_r` with respect to every weight and bias, from the `tape`
/// of `ar_mixture_log_prob_tape` on the same `u` and weights, written into
/// `grad_weights[k]` / `grad_biases[k]` (float32 arrays of the weights' shapes, every entry
/// overwritten).
#[pyfunction]
fn ar_mixture_backward<'py>(
    py: Python<'py>,
    model: Model<'py>,
    tape: &ArMixtureTape,
    u: PyReadonlyArray2<'py, f32>,
    g: PyReadonlyArray1<'py, f32>,
    mut grad_weights: Vec<PyReadwriteArray3<'py, f32>>,
    mut grad_biases: Vec<PyReadwriteArray3<'py, f32>>,
) -> PyResult<()> {
    let n = u.shape()[0];
    let m = model.core(tape.tape.cond_dim())?;
    let us = rows("u", &u, None, m.dof())?;
    let (gs, gw, gb) = grad_args(&model, &g, n, &mut grad_weights, &mut grad_biases)?;
    detached(py, || m.backward_tape(&tape.tape, us, gs, gw, gb))?.map_err(input_error)
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(ar_mixture_sample, m)?)?;
    m.add_function(wrap_pyfunction!(ar_mixture_log_prob, m)?)?;
    m.add_function(wrap_pyfunction!(ar_mixture_log_prob_grad, m)?)?;
    m.add_class::<ArMixtureTape>()?;
    m.add_function(wrap_pyfunction!(ar_mixture_log_prob_tape, m)?)?;
    m.add_function(wrap_pyfunction!(ar_mixture_backward, m)?)?;
    Ok(())
}
