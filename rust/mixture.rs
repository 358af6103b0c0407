//! Autoregressive Gaussian-mixture MLPs — the inverse-kinematics prior
//! (`mace.models.AutoregressiveIK`): batched sampling, and the exact log-likelihood with its
//! gradient with respect to every weight, on the float32 weights exactly as torch stores them.
//!
//! Model (normalised joints `u ∈ [−1, 1]`): joint `j`'s net maps `[c, u_0 … u_{j−1}]` (the
//! condition `c`, `cond_dim` numbers) through hidden LeakyReLU layers (slope 0.01) to `3K`
//! raw outputs `(logits, a, b)`; component `k` has weight `softmax(logits)_k`, mean
//! `mean_range · tanh(a_k)` and standard deviation `min_std_j + softplus(b_k)` (torch's
//! softplus: `b` itself above 20). Sampling picks a component by inverse CDF of a uniform,
//! adds `std · ε` to its mean and clips to `[−1, 1]`; the clipped value is what the later
//! joints are conditioned on. The log-likelihood is `Σ_j logsumexp_k (log w_k − z_k²/2 −
//! log std_k − log √(2π))`, `z_k = (u_j − mean_k) / std_k`, of the unclipped mixture.
//!
//! The matrix products run on the `gemm` crate (runtime-dispatched AVX-512 / AVX2 / scalar
//! kernels), one thread each; the batch is split over rayon's pool in fixed-size row chunks,
//! so results do not depend on the number of threads.

use crate::error::{InputError, Result};
use rayon::prelude::*;

/// Slope of the LeakyReLU (torch's default).
pub const LEAKY_SLOPE: f32 = 0.01;
/// Rows per rayon task when sampling and in the forward log-likelihood.
pub const ROW_CHUNK: usize = 256;
const HALF_LOG_2PI: f32 = 0.918_938_5;

/// `nets` MLPs of one shape with stacked weights: layer `k` has weights
/// `(nets, sizes[k], sizes[k + 1])` and biases `(nets, sizes[k + 1])`, row-major (torch's
/// `(J, fan_in, fan_out)` / `(J, 1, fan_out)` tensors, borrowed). Net `j` reads only the
/// first `cond_dim + j` rows of its first layer.
pub struct ArMixture<'a> {
    sizes: Vec<usize>,
    weights: Vec<&'a [f32]>,
    biases: Vec<&'a [f32]>,
    cond_dim: usize,
    components: usize,
    mean_range: f32,
    min_std: &'a [f32],
}

/// What [`ArMixture::forward_tape`] keeps for [`ArMixture::backward_tape`]: per net, its
/// input and every layer's output (feature-major), as autograd would.
pub struct Tape {
    n: usize,
    cond_dim: usize,
    nets: Vec<NetTape>,
}

impl Tape {
    /// Length of the condition the forward pass was conditioned on.
    pub fn cond_dim(&self) -> usize {
        self.cond_dim
    }
}

struct NetTape {
    inp: Vec<f32>,
    acts: Vec<Vec<f32>>,
}

/// One net's slices of the weight and bias gradients, layer by layer.
type NetGrads<'g> = (Vec<&'g mut [f32]>, Vec<&'g mut [f32]>);

/// The condition: one vector for every row, or one per row.
#[derive(Clone, Copy)]
pub enum Cond<'a> {
    Shared(&'a [f32]),
    PerRow(&'a [f32]),
}

impl<'a> ArMixture<'a> {
    /// Checks that the arrays fit together. `sizes` = `[input width, hidden…, 3 · components]`;
    /// net `j` has `cond_dim + j` inputs; `min_std` has one positive entry per joint.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        sizes: Vec<usize>,
        weights: Vec<&'a [f32]>,
        biases: Vec<&'a [f32]>,
        cond_dim: usize,
        components: usize,
        mean_range: f32,
        min_std: &'a [f32],
    ) -> Result<Self> {
        let dof = min_std.len();
        if dof == 0 || cond_dim == 0 || components == 0 {
            return Err(InputError::new(
                "min_std",
                "need at least one joint, one condition entry and one component",
            ));
        }
        if sizes.len() < 2 || weights.len() != sizes.len() - 1 || biases.len() != weights.len() {
            return Err(InputError::new(
                "weights",
                format!(
                    "expected {} weight and bias arrays for layer sizes {sizes:?}, got {} and {}",
                    sizes.len().saturating_sub(1),
                    weights.len(),
                    biases.len()
                ),
            ));
        }
        if sizes[sizes.len() - 1] != 3 * components {
            return Err(InputError::new(
                "weights",
                format!("the last layer must have 3 × {components} outputs, sizes {sizes:?}"),
            ));
        }
        if sizes[0] < cond_dim + dof - 1 || sizes.contains(&0) {
            return Err(InputError::new(
                "weights",
                format!(
                    "the first layer needs {} inputs, sizes {sizes:?}",
                    cond_dim + dof - 1
                ),
            ));
        }
        for k in 0..weights.len() {
            let want_w = dof * sizes[k] * sizes[k + 1];
            let want_b = dof * sizes[k + 1];
            if weights[k].len() != want_w || biases[k].len() != want_b {
                return Err(InputError::new(
                    "weights",
                    format!(
                        "layer {k}: expected {want_w} weights and {want_b} biases, got {} and {}",
                        weights[k].len(),
                        biases[k].len()
                    ),
                ));
            }
        }
        if !(mean_range.is_finite() && mean_range > 0.0) {
            return Err(InputError::new("mean_range", "must be a positive number"));
        }
        if min_std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(InputError::new("min_std", "must be positive and finite"));
        }
        Ok(Self {
            sizes,
            weights,
            biases,
            cond_dim,
            components,
            mean_range,
            min_std,
        })
    }

    /// Number of joints (nets).
    pub fn dof(&self) -> usize {
        self.min_std.len()
    }

    fn layers(&self) -> usize {
        self.weights.len()
    }

    fn outputs(&self) -> usize {
        3 * self.components
    }

    fn fan_in(&self, j: usize, k: usize) -> usize {
        if k == 0 {
            self.cond_dim + j
        } else {
            self.sizes[k]
        }
    }

    /// Net `j`'s layer `k`: weights `(sizes[k], sizes[k+1])` (all rows) and bias.
    fn layer(&self, j: usize, k: usize) -> (&[f32], &[f32]) {
        let (fi, fo) = (self.sizes[k], self.sizes[k + 1]);
        (
            &self.weights[k][j * fi * fo..(j + 1) * fi * fo],
            &self.biases[k][j * fo..(j + 1) * fo],
        )
    }

    /// Feature-major layer: `out (fan_out × cols) = Wᵀ · x[:fan_in] + b`, then the LeakyReLU
    /// unless it is the last layer. `x` is `(≥ fan_in) × cols` (feature rows of `cols`
    /// samples), `out` `fan_out × cols`.
    fn apply_layer(&self, j: usize, k: usize, x: &[f32], cols: usize, out: &mut [f32]) {
        let (w, b) = self.layer(j, k);
        let (fi, fo) = (self.fan_in(j, k), self.sizes[k + 1]);
        let out = &mut out[..fo * cols];
        // SAFETY: W is fi × fo row-major (its first fi rows), so Wᵀ (fo × fi) has column
        // stride fo and row stride 1; x holds ≥ fi rows of `cols`; out holds fo × cols.
        unsafe {
            matmul(
                fo,
                cols,
                fi,
                out.as_mut_ptr(),
                cols,
                false,
                w.as_ptr(),
                fo,
                1,
                x.as_ptr(),
                1,
                cols,
            );
        }
        let last = k + 1 == self.layers();
        for (row, &bias) in out.chunks_exact_mut(cols).zip(b) {
            if last {
                row.iter_mut().for_each(|v| *v += bias);
            } else {
                // max(v, slope·v) is the LeakyReLU for slope < 1 (NaN stays NaN), branch-free
                row.iter_mut().for_each(|v| {
                    let z = *v + bias;
                    *v = z.max(z * LEAKY_SLOPE);
                });
            }
        }
    }

    /// Net `j` on the feature-major input `x` (`≥ cond_dim + j` rows of `cols`); returns the
    /// `3K × cols` outputs, in `bufs[0]` or `bufs[1]` (each `≥ max width × cols`).
    fn forward<'s>(
        &self,
        j: usize,
        x: &[f32],
        cols: usize,
        bufs: &'s mut [Vec<f32>; 2],
    ) -> &'s [f32] {
        let [a, b] = bufs;
        let (mut src, mut dst): (&mut Vec<f32>, &mut Vec<f32>) = (a, b);
        for k in 0..self.layers() {
            if k == 0 {
                self.apply_layer(j, 0, x, cols, dst);
            } else {
                self.apply_layer(j, k, &src[..], cols, dst);
            }
            std::mem::swap(&mut src, &mut dst);
        }
        let src: &'s Vec<f32> = src;
        &src[..self.outputs() * cols]
    }

    fn max_width(&self) -> usize {
        self.sizes[1..].iter().copied().max().unwrap_or(1)
    }

    /// Mixture of column `c` of the feature-major raw outputs `out` (`3K × cols`): softmax
    /// weights, means and stds of joint `j`.
    fn mixture(&self, j: usize, out: &[f32], cols: usize, c: usize, st: &mut Stats) {
        let kk = self.components;
        let at = |i: usize| out[i * cols + c];
        let m = (0..kk).map(at).fold(f32::NEG_INFINITY, f32::max);
        let mut total = 0.0f32;
        for i in 0..kk {
            total += (at(i) - m).exp();
        }
        let lse = m + total.ln();
        for i in 0..kk {
            st.logw[i] = at(i) - lse;
            st.w[i] = st.logw[i].exp();
            st.t[i] = at(kk + i).tanh();
            st.mu[i] = self.mean_range * st.t[i];
            st.b[i] = at(2 * kk + i);
            st.sd[i] = self.min_std[j] + softplus(st.b[i]);
        }
    }

    /// Joint `j`'s log-density of rows `r0 .. r0 + rows` of `u`, from its net's raw outputs
    /// `out` (`3K × rows`, feature-major).
    fn log_densities(&self, j: usize, out: &[f32], u: &[f32], r0: usize, rows: usize) -> Vec<f32> {
        let mut st = Stats::new(self.components);
        (0..rows)
            .map(|r| {
                self.mixture(j, out, rows, r, &mut st);
                st.log_density(u[(r0 + r) * self.dof() + j])
            })
            .collect()
    }

    /// Draws `u (n × dof)` given the uniforms `pick` and normals `eps` (both `n × dof`).
    pub fn sample(&self, cond: Cond<'_>, pick: &[f32], eps: &[f32], u: &mut [f32]) -> Result<()> {
        let dof = self.dof();
        let n = u.len() / dof;
        if u.len() != n * dof || pick.len() != n * dof || eps.len() != n * dof {
            return Err(InputError::new(
                "pick",
                "pick, eps and u must all be (n, dof)",
            ));
        }
        self.check_cond(cond, n)?;
        // one condition for all rows: joint 0's net sees the same input everywhere
        let first = match cond {
            Cond::Shared(c) => {
                let mut bufs = [vec![0.0; self.max_width()], vec![0.0; self.max_width()]];
                Some(self.forward(0, c, 1, &mut bufs).to_vec())
            }
            Cond::PerRow(_) => None,
        };
        let per = ROW_CHUNK * dof;
        u.par_chunks_mut(per)
            .zip(pick.par_chunks(per).zip(eps.par_chunks(per)))
            .enumerate()
            .for_each(|(c, (u, (pick, eps)))| {
                self.sample_chunk(cond, c * ROW_CHUNK, first.as_deref(), pick, eps, u)
            });
        Ok(())
    }

    fn check_cond(&self, cond: Cond<'_>, n: usize) -> Result<()> {
        let ok = match cond {
            Cond::Shared(c) => c.len() == self.cond_dim,
            Cond::PerRow(c) => c.len() == n * self.cond_dim,
        };
        if ok {
            Ok(())
        } else {
            Err(InputError::new(
                "cond",
                format!("expected ({},) or ({n}, {})", self.cond_dim, self.cond_dim),
            ))
        }
    }

    /// Feature-major input of rows `r0 .. r0 + rows`: the condition, then `joints` joints
    /// `u_0 …` of `u` (`n × dof`) — `(cond_dim + joints) × rows`. Without `u` the joints'
    /// rows are left zero (the sampler fills them in as it draws).
    fn input(
        &self,
        cond: Cond<'_>,
        u: Option<&[f32]>,
        joints: usize,
        r0: usize,
        rows: usize,
    ) -> Vec<f32> {
        let (dof, cd) = (self.dof(), self.cond_dim);
        let mut inp = vec![0.0f32; (cd + joints) * rows];
        for r in 0..rows {
            let g = r0 + r;
            let c = match cond {
                Cond::Shared(c) => c,
                Cond::PerRow(c) => &c[g * cd..(g + 1) * cd],
            };
            for (f, v) in c.iter().enumerate() {
                inp[f * rows + r] = *v;
            }
            if let Some(u) = u {
                for i in 0..joints {
                    inp[(cd + i) * rows + r] = u[g * dof + i];
                }
            }
        }
        inp
    }

    fn sample_chunk(
        &self,
        cond: Cond<'_>,
        row0: usize,
        first: Option<&[f32]>,
        pick: &[f32],
        eps: &[f32],
        u: &mut [f32],
    ) {
        let (dof, cd, kk) = (self.dof(), self.cond_dim, self.components);
        let rows = u.len() / dof;
        // the joints' rows are filled in as they are drawn
        let mut inp = self.input(cond, None, dof, row0, rows);
        let width = self.max_width();
        let mut bufs = [vec![0.0f32; rows * width], vec![0.0f32; rows * width]];
        let mut st = Stats::new(kk);
        for j in 0..dof {
            let (out, cols) = match (j, first) {
                (0, Some(f)) => (f, 1),
                _ => (self.forward(j, &inp, rows, &mut bufs), rows),
            };
            for r in 0..rows {
                self.mixture(j, out, cols, if cols == 1 { 0 } else { r }, &mut st);
                // inverse CDF: k = #{cumulative weights (all but the last) below the uniform}
                let p = pick[r * dof + j];
                let mut k = 0;
                let mut cdf = 0.0f32;
                for wi in &st.w[..kk - 1] {
                    cdf += wi;
                    k += usize::from(p > cdf);
                }
                let v = (st.mu[k] + st.sd[k] * eps[r * dof + j]).clamp(-1.0, 1.0);
                u[r * dof + j] = v;
                inp[(cd + j) * rows + r] = v;
            }
        }
    }

    /// Per-row log-likelihood `lp (n,)` of normalised joints `u (n × dof)` (the sum over
    /// joints of the mixture log-densities; the Jacobian of the normalisation not included).
    pub fn log_prob(&self, cond: Cond<'_>, u: &[f32], lp: &mut [f32]) -> Result<()> {
        let dof = self.dof();
        let n = lp.len();
        if u.len() != n * dof {
            return Err(InputError::new("u", format!("expected ({n}, {dof})")));
        }
        self.check_cond(cond, n)?;
        let chunks = n.div_ceil(ROW_CHUNK);
        let parts: Vec<Vec<f32>> = (0..chunks * dof)
            .into_par_iter()
            .map(|t| {
                let (c, j) = (t / dof, t % dof);
                let r0 = c * ROW_CHUNK;
                let rows = ROW_CHUNK.min(n - r0);
                let inp = self.input(cond, Some(u), j, r0, rows);
                let width = self.max_width();
                let mut bufs = [vec![0.0f32; rows * width], vec![0.0f32; rows * width]];
                let out = self.forward(j, &inp, rows, &mut bufs);
                self.log_densities(j, out, u, r0, rows)
            })
            .collect();
        lp.fill(0.0);
        for (t, part) in parts.iter().enumerate() {
            let r0 = (t / dof) * ROW_CHUNK;
            for (r, v) in part.iter().enumerate() {
                lp[r0 + r] += v;
            }
        }
        Ok(())
    }

    /// The log-likelihood as [`ArMixture::log_prob`] (nets in parallel, rows not split) and
    /// the [`Tape`] its gradient needs.
    pub fn forward_tape(&self, cond: Cond<'_>, u: &[f32]) -> Result<(Vec<f32>, Tape)> {
        let dof = self.dof();
        let n = u.len() / dof;
        if u.len() != n * dof {
            return Err(InputError::new("u", format!("expected (n, {dof})")));
        }
        self.check_cond(cond, n)?;
        let parts: Vec<(NetTape, Vec<f32>)> = (0..dof)
            .into_par_iter()
            .map(|j| self.net_forward(j, cond, u, n))
            .collect();
        let mut lp = vec![0.0f32; n];
        let mut nets = Vec::with_capacity(dof);
        for (tape, part) in parts {
            for (l, v) in lp.iter_mut().zip(&part) {
                *l += v;
            }
            nets.push(tape);
        }
        Ok((
            lp,
            Tape {
                n,
                cond_dim: self.cond_dim,
                nets,
            },
        ))
    }

    /// The gradient of `Σ_r g_r · lp_r` with respect to every weight and bias from the
    /// `tape` of [`ArMixture::forward_tape`] on the same `u` and weights, written into
    /// `grad_w[k]` / `grad_b[k]` (the stacked shapes of the weights; every entry overwritten,
    /// the first layer's unused rows with 0). The nets run in parallel.
    pub fn backward_tape(
        &self,
        tape: &Tape,
        u: &[f32],
        g: &[f32],
        grad_w: Vec<&mut [f32]>,
        grad_b: Vec<&mut [f32]>,
    ) -> Result<()> {
        let (dof, n, layers) = (self.dof(), g.len(), self.layers());
        let fits = tape.n == n
            && tape.cond_dim == self.cond_dim
            && tape.nets.len() == dof
            && tape.nets.iter().all(|t| {
                t.acts.len() == layers
                    && t.acts
                        .iter()
                        .enumerate()
                        .all(|(k, a)| a.len() == self.sizes[k + 1] * n)
            });
        if !fits || u.len() != n * dof {
            return Err(InputError::new(
                "tape",
                format!("the tape does not come from this model on {n} rows of u"),
            ));
        }
        if grad_w.len() != layers || grad_b.len() != layers {
            return Err(InputError::new(
                "grads",
                format!("expected {layers} arrays each"),
            ));
        }
        // per net: its slice of every layer's gradient arrays
        let mut per_net: Vec<NetGrads<'_>> = (0..dof).map(|_| (Vec::new(), Vec::new())).collect();
        for (k, (gw, gb)) in grad_w.into_iter().zip(grad_b).enumerate() {
            let (fi, fo) = (self.sizes[k], self.sizes[k + 1]);
            if gw.len() != dof * fi * fo || gb.len() != dof * fo {
                return Err(InputError::new("grads", format!("layer {k}: wrong size")));
            }
            for (j, (w, b)) in gw
                .chunks_exact_mut(fi * fo)
                .zip(gb.chunks_exact_mut(fo))
                .enumerate()
            {
                per_net[j].0.push(w);
                per_net[j].1.push(b);
            }
        }
        per_net
            .into_par_iter()
            .zip(&tape.nets)
            .enumerate()
            .for_each(|(j, (grads, nt))| self.net_backward(j, nt, u, g, grads));
        Ok(())
    }

    /// [`ArMixture::forward_tape`] then [`ArMixture::backward_tape`]; returns `lp`.
    pub fn log_prob_backward(
        &self,
        cond: Cond<'_>,
        u: &[f32],
        g: &[f32],
        grad_w: Vec<&mut [f32]>,
        grad_b: Vec<&mut [f32]>,
    ) -> Result<Vec<f32>> {
        if u.len() != g.len() * self.dof() {
            return Err(InputError::new("g", "expected one entry per row of u"));
        }
        let (lp, tape) = self.forward_tape(cond, u)?;
        self.backward_tape(&tape, u, g, grad_w, grad_b)?;
        Ok(lp)
    }

    /// Net `j`'s forward pass on all `n` rows, keeping its input and every layer's output;
    /// returns them and its per-row log-density.
    fn net_forward(&self, j: usize, cond: Cond<'_>, u: &[f32], n: usize) -> (NetTape, Vec<f32>) {
        let layers = self.layers();
        let inp = self.input(cond, Some(u), j, 0, n);
        let mut acts: Vec<Vec<f32>> = Vec::with_capacity(layers);
        for k in 0..layers {
            let mut out = vec![0.0f32; self.sizes[k + 1] * n];
            match k {
                0 => self.apply_layer(j, 0, &inp, n, &mut out),
                _ => self.apply_layer(j, k, &acts[k - 1], n, &mut out),
            }
            acts.push(out);
        }
        let lp = self.log_densities(j, &acts[layers - 1], u, 0, n);
        (NetTape { inp, acts }, lp)
    }

    fn net_backward(
        &self,
        j: usize,
        nt: &NetTape,
        u: &[f32],
        g: &[f32],
        (mut gw, mut gb): NetGrads<'_>,
    ) {
        let (n, dof, layers, no) = (g.len(), self.dof(), self.layers(), self.outputs());
        if let Some(first) = gw.first_mut() {
            let used = self.fan_in(j, 0) * self.sizes[1];
            first[used..].fill(0.0);
        }
        if n == 0 {
            for a in gw.iter_mut().chain(gb.iter_mut()) {
                a.fill(0.0);
            }
            return;
        }
        let (inp, acts) = (&nt.inp, &nt.acts);
        // d(Σ g·lp)/d(raw outputs), feature-major
        let out = &acts[layers - 1];
        let mut dz = vec![0.0f32; no * n];
        let mut st = Stats::new(self.components);
        let mut d = vec![0.0f32; no];
        for r in 0..n {
            self.mixture(j, out, n, r, &mut st);
            st.log_density(u[r * dof + j]);
            st.grad(self.mean_range, g[r], &mut d);
            for (i, di) in d.iter().enumerate() {
                dz[i * n + r] = *di;
            }
        }
        for k in (0..layers).rev() {
            let fo = self.sizes[k + 1];
            let fi = self.fan_in(j, k);
            let h: &[f32] = if k == 0 { inp } else { &acts[k - 1] };
            // SAFETY: dW (fi × fo, row-major) = Hᵀ-major (fi × n) · dZᵀ-major transposed
            // (n × fo: column stride n, row stride 1).
            unsafe {
                matmul(
                    fi,
                    fo,
                    n,
                    gw[k].as_mut_ptr(),
                    fo,
                    false,
                    h.as_ptr(),
                    1,
                    n,
                    dz.as_ptr(),
                    n,
                    1,
                );
            }
            for (b, row) in gb[k].iter_mut().zip(dz.chunks_exact(n)) {
                *b = row.iter().sum();
            }
            if k > 0 {
                let (w, _) = self.layer(j, k);
                let mut dh = vec![0.0f32; fi * n];
                // SAFETY: dH (fi × n) = W (fi × fo, row-major) · dZ (fo × n).
                unsafe {
                    matmul(
                        fi,
                        n,
                        fo,
                        dh.as_mut_ptr(),
                        n,
                        false,
                        w.as_ptr(),
                        1,
                        fo,
                        dz.as_ptr(),
                        1,
                        n,
                    );
                }
                for (d, a) in dh.iter_mut().zip(&acts[k - 1]) {
                    *d *= if *a > 0.0 { 1.0 } else { LEAKY_SLOPE };
                }
                dz = dh;
            }
        }
    }
}

/// One sample's mixture (of one joint), kept for the log-density and its gradient.
struct Stats {
    logw: Vec<f32>,
    w: Vec<f32>,
    t: Vec<f32>,
    mu: Vec<f32>,
    b: Vec<f32>,
    sd: Vec<f32>,
    z: Vec<f32>,
    resp: Vec<f32>,
}

impl Stats {
    fn new(k: usize) -> Self {
        let v = || vec![0.0f32; k];
        Self {
            logw: v(),
            w: v(),
            t: v(),
            mu: v(),
            b: v(),
            sd: v(),
            z: v(),
            resp: v(),
        }
    }

    /// log-density of `x` under the mixture of the last [`ArMixture::mixture`].
    fn log_density(&mut self, x: f32) -> f32 {
        let mut cmax = f32::NEG_INFINITY;
        for i in 0..self.w.len() {
            self.z[i] = (x - self.mu[i]) / self.sd[i];
            let c = self.logw[i] - 0.5 * self.z[i] * self.z[i] - self.sd[i].ln() - HALF_LOG_2PI;
            self.resp[i] = c;
            cmax = cmax.max(c);
        }
        let mut total = 0.0f32;
        for r in &mut self.resp {
            *r = (*r - cmax).exp();
            total += *r;
        }
        for r in &mut self.resp {
            *r /= total;
        }
        cmax + total.ln()
    }

    /// `g ·` d(log-density)/d(raw outputs) of the last [`Stats::log_density`] into `d (3K)`.
    fn grad(&self, mean_range: f32, g: f32, d: &mut [f32]) {
        let kk = self.w.len();
        for i in 0..kk {
            let (r, z, sd, t) = (self.resp[i], self.z[i], self.sd[i], self.t[i]);
            d[i] = g * (r - self.w[i]);
            d[kk + i] = g * r * z / sd * mean_range * (1.0 - t * t);
            d[2 * kk + i] = g * r * (z * z - 1.0) / sd * softplus_grad(self.b[i]);
        }
    }
}

/// torch's softplus (beta 1, threshold 20).
fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

fn softplus_grad(x: f32) -> f32 {
    if x > 20.0 {
        1.0
    } else {
        1.0 / (1.0 + (-x).exp())
    }
}

/// `dst (m × n, row stride dst_rs) (+)= lhs (m × k) · rhs (k × n)`, strides in elements
/// (`*_cs` between columns, `*_rs` between rows); single-threaded.
///
/// # Safety
/// The pointers must cover the described layouts, and `dst` must not alias the inputs.
#[allow(clippy::too_many_arguments)]
unsafe fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    dst_rs: usize,
    accumulate: bool,
    lhs: *const f32,
    lhs_cs: usize,
    lhs_rs: usize,
    rhs: *const f32,
    rhs_cs: usize,
    rhs_rs: usize,
) {
    gemm::gemm(
        m,
        n,
        k,
        dst,
        1,
        dst_rs as isize,
        accumulate,
        lhs,
        lhs_cs as isize,
        lhs_rs as isize,
        rhs,
        rhs_cs as isize,
        rhs_rs as isize,
        1.0,
        1.0,
        false,
        false,
        false,
        gemm::Parallelism::None,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Rng;

    type Grads = (Vec<f32>, Vec<Vec<f32>>, Vec<Vec<f32>>);

    /// A random model (float32 weights of `sizes`) with `dof` joints.
    struct Owned {
        sizes: Vec<usize>,
        w: Vec<Vec<f32>>,
        b: Vec<Vec<f32>>,
        min_std: Vec<f32>,
        cd: usize,
        k: usize,
    }

    fn owned(seed: u64, dof: usize, cd: usize, hidden: &[usize], k: usize) -> Owned {
        let mut rng = Rng(seed);
        let mut sizes = vec![cd + dof - 1];
        sizes.extend_from_slice(hidden);
        sizes.push(3 * k);
        let mut w = Vec::new();
        let mut b = Vec::new();
        for l in 0..sizes.len() - 1 {
            let s = 2.0 / (sizes[l] as f64).sqrt();
            w.push(
                (0..dof * sizes[l] * sizes[l + 1])
                    .map(|_| ((rng.unit() - 0.5) * s) as f32)
                    .collect(),
            );
            b.push(
                (0..dof * sizes[l + 1])
                    .map(|_| ((rng.unit() - 0.5) * 0.5) as f32)
                    .collect(),
            );
        }
        let min_std = (0..dof).map(|j| 0.01 + 0.002 * j as f32).collect();
        Owned {
            sizes,
            w,
            b,
            min_std,
            cd,
            k,
        }
    }

    impl Owned {
        fn model(&self) -> ArMixture<'_> {
            ArMixture::new(
                self.sizes.clone(),
                self.w.iter().map(|v| &v[..]).collect(),
                self.b.iter().map(|v| &v[..]).collect(),
                self.cd,
                self.k,
                1.1,
                &self.min_std,
            )
            .unwrap()
        }

        /// `(lp, weight gradients, bias gradients)`, the gradients pre-filled with NaN (so
        /// that an entry left unwritten shows).
        fn backward(&self, cond: Cond<'_>, u: &[f32], g: &[f32]) -> Grads {
            let mut gw: Vec<Vec<f32>> = self.w.iter().map(|v| vec![f32::NAN; v.len()]).collect();
            let mut gb: Vec<Vec<f32>> = self.b.iter().map(|v| vec![f32::NAN; v.len()]).collect();
            let lp = self
                .model()
                .log_prob_backward(
                    cond,
                    u,
                    g,
                    gw.iter_mut().map(|v| &mut v[..]).collect(),
                    gb.iter_mut().map(|v| &mut v[..]).collect(),
                )
                .unwrap();
            (lp, gw, gb)
        }

        /// f64 reference: net `j`'s raw outputs for one input row.
        fn net(&self, j: usize, x: &[f64]) -> Vec<f64> {
            let mut h: Vec<f64> = x.to_vec();
            let layers = self.sizes.len() - 1;
            for l in 0..layers {
                let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
                let w = &self.w[l][j * fi * fo..(j + 1) * fi * fo];
                let mut out: Vec<f64> = self.b[l][j * fo..(j + 1) * fo]
                    .iter()
                    .map(|&v| v as f64)
                    .collect();
                for (i, hi) in h.iter().enumerate() {
                    for o in 0..fo {
                        out[o] += hi * w[i * fo + o] as f64;
                    }
                }
                if l + 1 < layers {
                    out.iter_mut()
                        .for_each(|v| *v = if *v > 0.0 { *v } else { 0.01 * *v });
                }
                h = out;
            }
            h
        }

        /// f64 reference: (weights, means, stds) of joint `j`.
        fn mix(&self, j: usize, out: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
            let k = self.k;
            let m = out[..k].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let z: f64 = out[..k].iter().map(|l| (l - m).exp()).sum();
            let w = out[..k].iter().map(|l| (l - m).exp() / z).collect();
            let mu = out[k..2 * k].iter().map(|a| 1.1 * a.tanh()).collect();
            let sd = out[2 * k..]
                .iter()
                .map(|b| self.min_std[j] as f64 + b.exp().ln_1p())
                .collect();
            (w, mu, sd)
        }

        fn log_prob_row(&self, c: &[f64], u: &[f64]) -> f64 {
            let dof = self.min_std.len();
            (0..dof)
                .map(|j| {
                    let x: Vec<f64> = c.iter().chain(&u[..j]).copied().collect();
                    let (w, mu, sd) = self.mix(j, &self.net(j, &x));
                    let p: f64 = (0..self.k)
                        .map(|i| {
                            let z = (u[j] - mu[i]) / sd[i];
                            w[i] * (-0.5 * z * z).exp()
                                / (sd[i] * (2.0 * std::f64::consts::PI).sqrt())
                        })
                        .sum();
                    p.ln()
                })
                .sum()
        }
    }

    fn uniforms(seed: u64, n: usize) -> Vec<f32> {
        let mut rng = Rng(seed);
        (0..n).map(|_| rng.unit() as f32).collect()
    }

    fn normals(seed: u64, n: usize) -> Vec<f32> {
        let mut rng = Rng(seed);
        (0..n)
            .map(|_| {
                let (a, b) = (rng.unit().max(1e-12), rng.unit());
                ((-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()) as f32
            })
            .collect()
    }

    #[test]
    fn sampling_matches_an_f64_reference() {
        let (dof, cd, n) = (4, 3, 700); // 700: several row chunks and a partial one
        let o = owned(7, dof, cd, &[24, 19], 2);
        let m = o.model();
        let c = [0.3f32, -0.2, 0.5];
        let (pick, eps) = (uniforms(11, n * dof), normals(13, n * dof));
        for shared in [true, false] {
            let per_row: Vec<f32> = (0..n).flat_map(|_| c).collect();
            let cond = if shared {
                Cond::Shared(&c)
            } else {
                Cond::PerRow(&per_row)
            };
            let mut u = vec![0.0f32; n * dof];
            m.sample(cond, &pick, &eps, &mut u).unwrap();
            let mut worst = 0.0f64;
            for r in 0..n {
                let mut x: Vec<f64> = c.iter().map(|&v| v as f64).collect();
                for j in 0..dof {
                    let (w, mu, sd) = o.mix(j, &o.net(j, &x));
                    let p = pick[r * dof + j] as f64;
                    let k = usize::from(p > w[0]); // two components
                    let v = (mu[k] + sd[k] * eps[r * dof + j] as f64).clamp(-1.0, 1.0);
                    worst = worst.max((v - u[r * dof + j] as f64).abs());
                    x.push(u[r * dof + j] as f64); // condition on what was drawn
                }
            }
            assert!(worst < 1e-4, "shared={shared}: max deviation {worst}");
            assert!(u.iter().all(|v| (-1.0..=1.0).contains(v)));
        }
    }

    #[test]
    fn sampling_does_not_depend_on_the_thread_count() {
        let (dof, n) = (3, 1000);
        let o = owned(3, dof, 2, &[32, 32], 3);
        let m = o.model();
        let (pick, eps) = (uniforms(5, n * dof), normals(6, n * dof));
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut u = vec![0.0f32; n * dof];
            pool.install(|| m.sample(Cond::Shared(&[0.1, 0.2]), &pick, &eps, &mut u))
                .unwrap();
            u
        };
        let one = run(1);
        assert_eq!(one, run(3));
        let mut lp1 = vec![0.0f32; n];
        let mut lp3 = vec![0.0f32; n];
        let pool1 = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let pool3 = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        pool1
            .install(|| m.log_prob(Cond::Shared(&[0.1, 0.2]), &one, &mut lp1))
            .unwrap();
        pool3
            .install(|| m.log_prob(Cond::Shared(&[0.1, 0.2]), &one, &mut lp3))
            .unwrap();
        assert_eq!(lp1, lp3);
    }

    #[test]
    fn log_prob_matches_an_f64_reference() {
        // fewer rows than joints too (a tuning's 2 elites)
        for n in [1, 2, 3, 300] {
            log_prob_case(n);
        }
    }

    fn log_prob_case(n: usize) {
        let (dof, cd) = (4, 3);
        let o = owned(17, dof, cd, &[20, 20, 20], 2);
        let m = o.model();
        let u: Vec<f32> = uniforms(19, n * dof)
            .iter()
            .map(|v| 2.0 * v - 1.0)
            .collect();
        let cond: Vec<f32> = uniforms(23, n * cd);
        let mut lp = vec![0.0f32; n];
        m.log_prob(Cond::PerRow(&cond), &u, &mut lp).unwrap();
        for r in 0..n {
            let c: Vec<f64> = cond[r * cd..(r + 1) * cd]
                .iter()
                .map(|&v| v as f64)
                .collect();
            let x: Vec<f64> = u[r * dof..(r + 1) * dof]
                .iter()
                .map(|&v| v as f64)
                .collect();
            let want = o.log_prob_row(&c, &x);
            assert!(
                (lp[r] as f64 - want).abs() < 1e-3 * want.abs().max(1.0),
                "{n} rows, row {r}: {} vs {want}",
                lp[r]
            );
        }
        // the backward's by-product is the same log-likelihood
        let (lp2, gw, gb) = o.backward(Cond::PerRow(&cond), &u, &vec![1.0; n]);
        for (a, b) in lp.iter().zip(&lp2) {
            assert!((a - b).abs() <= 1e-4 * a.abs().max(1.0));
        }
        assert!(
            gw.iter()
                .chain(&gb)
                .all(|v| v.iter().all(|x| x.is_finite())),
            "every entry written"
        );
    }

    #[test]
    fn gradient_matches_finite_differences() {
        gradient_case(9);
        gradient_case(2); // fewer rows than joints
    }

    fn gradient_case(n: usize) {
        let dof = 3;
        let cd = 2;
        let mut o = owned(29, dof, cd, &[12, 10], 2);
        let u: Vec<f32> = uniforms(31, n * dof)
            .iter()
            .map(|v| 1.6 * v - 0.8)
            .collect();
        let c = [0.2f32, -0.4];
        let g: Vec<f32> = (0..n).map(|r| 0.5 - 0.1 * r as f32).collect();
        let (_, gw, gb) = o.backward(Cond::Shared(&c), &u, &g);
        let objective = |o: &Owned| -> f64 {
            let cc: Vec<f64> = c.iter().map(|&v| v as f64).collect();
            (0..n)
                .map(|r| {
                    let x: Vec<f64> = u[r * dof..(r + 1) * dof]
                        .iter()
                        .map(|&v| v as f64)
                        .collect();
                    g[r] as f64 * o.log_prob_row(&cc, &x)
                })
                .sum()
        };
        let mut rng = Rng(37);
        let mut checked = 0;
        for layer in 0..o.w.len() {
            for bias in [false, true] {
                for _ in 0..12 {
                    let len = if bias {
                        o.b[layer].len()
                    } else {
                        o.w[layer].len()
                    };
                    let i = (rng.unit() * len as f64) as usize;
                    let h = 1e-3f32;
                    let get = |o: &mut Owned| -> *mut f32 {
                        if bias {
                            &mut o.b[layer][i]
                        } else {
                            &mut o.w[layer][i]
                        }
                    };
                    // SAFETY: the pointer is into `o`, used before `o` is borrowed again.
                    let v0 = unsafe { *get(&mut o) };
                    unsafe { *get(&mut o) = v0 + h };
                    let up = objective(&o);
                    unsafe { *get(&mut o) = v0 - h };
                    let down = objective(&o);
                    unsafe { *get(&mut o) = v0 };
                    let fd = (up - down) / (2.0 * h as f64);
                    let an = if bias { gb[layer][i] } else { gw[layer][i] } as f64;
                    assert!(
                        (fd - an).abs() < 2e-3 * fd.abs().max(1.0),
                        "layer {layer} bias={bias} entry {i}: {an} vs {fd}"
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 72);
        // the first layer's rows beyond a net's inputs get exactly zero
        let (fi, fo) = (o.sizes[0], o.sizes[1]);
        for j in 0..dof {
            let rows = &gw[0][j * fi * fo..(j + 1) * fi * fo];
            assert!(rows[(cd + j) * fo..].iter().all(|v| *v == 0.0));
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        let o = owned(41, 3, 2, &[8], 2);
        let m = o.model();
        let mut u = vec![0.0f32; 6];
        assert!(m
            .sample(Cond::Shared(&[0.0]), &[0.5; 6], &[0.0; 6], &mut u)
            .is_err());
        assert!(m
            .sample(Cond::Shared(&[0.0, 0.0]), &[0.5; 5], &[0.0; 6], &mut u)
            .is_err());
        assert!(m
            .sample(Cond::PerRow(&[0.0; 3]), &[0.5; 6], &[0.0; 6], &mut u)
            .is_err());
        let mut lp = vec![0.0f32; 3];
        assert!(m
            .log_prob(Cond::Shared(&[0.0, 0.0]), &[0.0; 6], &mut lp)
            .is_err());
        let w: Vec<&[f32]> = o.w.iter().map(|v| &v[..]).collect();
        let b: Vec<&[f32]> = o.b.iter().map(|v| &v[..]).collect();
        assert!(ArMixture::new(
            o.sizes.clone(),
            w[..1].to_vec(),
            b.clone(),
            2,
            2,
            1.1,
            &o.min_std
        )
        .is_err());
        assert!(
            ArMixture::new(o.sizes.clone(), w.clone(), b.clone(), 2, 3, 1.1, &o.min_std).is_err()
        );
        assert!(ArMixture::new(
            o.sizes.clone(),
            w.clone(),
            b.clone(),
            2,
            2,
            -1.0,
            &o.min_std
        )
        .is_err());
        assert!(ArMixture::new(o.sizes.clone(), w, b, 2, 2, 1.1, &[0.1, 0.0, 0.1]).is_err());
        // a tape from other rows does not fit
        let (_, tape) = m
            .forward_tape(Cond::Shared(&[0.0, 0.0]), &[0.0; 6])
            .unwrap();
        let mut gw: Vec<Vec<f32>> = o.w.iter().map(|v| vec![0.0; v.len()]).collect();
        let mut gb: Vec<Vec<f32>> = o.b.iter().map(|v| vec![0.0; v.len()]).collect();
        fn grads(v: &mut [Vec<f32>]) -> Vec<&mut [f32]> {
            v.iter_mut().map(|v| &mut v[..]).collect()
        }
        assert!(m
            .backward_tape(&tape, &[0.0; 3], &[1.0], grads(&mut gw), grads(&mut gb))
            .is_err());
        m.backward_tape(&tape, &[0.0; 6], &[1.0; 2], grads(&mut gw), grads(&mut gb))
            .unwrap();
        // an empty batch is fine
        let mut none: Vec<f32> = Vec::new();
        m.sample(Cond::Shared(&[0.0, 0.0]), &[], &[], &mut none)
            .unwrap();
    }
}
