//! The spatial chunked layout of a reference cloud that the kNN kernels search.
//!
//! Points are ordered along a Morton (Z-order) curve, so that each chunk of [`LANES`]
//! consecutive points is spatially compact; they are stored as structure-of-arrays, the last
//! chunk padded with points at infinity. Every chunk
//! carries its bounding box, so a query can skip every chunk whose box lies farther than a
//! distance it already knows is beaten `k` times.

use crate::real::{fmax, fmin, Real};

/// Points per chunk (one AVX-512 register of f32).
pub const LANES: usize = 16;

/// A reference cloud laid out for the kNN kernels.
#[derive(Debug, Clone)]
pub struct Layout<T> {
    pub(crate) x: Vec<T>,
    pub(crate) y: Vec<T>,
    pub(crate) z: Vec<T>,
    /// Original index of every slot (`u32::MAX` for padding).
    pub(crate) idx: Vec<u32>,
    /// Per-chunk bounding boxes in groups of `LANES` chunks: `boxes[g][2a]` holds the lower
    /// and `boxes[g][2a + 1]` the upper bound on axis `a` of chunks `g·LANES..`; the last
    /// group is padded with empty boxes (+inf, −inf).
    pub(crate) boxes: Vec<[[T; LANES]; 6]>,
    len: usize,
}

impl<T: Real> Layout<T> {
    /// Lays out `points` (xyz interleaved); with `mask`, only the points whose entry is true.
    pub fn new(points: &[T], mask: Option<&[bool]>) -> Self {
        let coord = |i: u32, a: usize| points[3 * i as usize + a];
        let mut ids: Vec<u32> = (0..points.len() as u32 / 3)
            .filter(|&i| mask.is_none_or(|m| m[i as usize]))
            .collect();
        let len = ids.len();
        spatial_order(&mut ids, &coord);
        let n_chunks = len.div_ceil(LANES).max(1);
        let slots = n_chunks * LANES;
        let mut idx = ids;
        idx.resize(slots, u32::MAX);
        let pick = |a: usize| -> Vec<T> {
            idx.iter()
                .map(|&i| {
                    if i == u32::MAX {
                        T::INFINITY
                    } else {
                        coord(i, a)
                    }
                })
                .collect()
        };
        let (x, y, z) = (pick(0), pick(1), pick(2));
        let empty: [[T; LANES]; 6] = std::array::from_fn(|j| {
            [if j % 2 == 0 {
                T::INFINITY
            } else {
                T::NEG_INFINITY
            }; LANES]
        });
        let mut boxes = vec![empty; n_chunks.div_ceil(LANES)];
        for (s, &i) in idx.iter().enumerate().take(len) {
            let (g, l) = (s / (LANES * LANES), (s / LANES) % LANES);
            for a in 0..3 {
                let v = coord(i, a);
                boxes[g][2 * a][l] = fmin(boxes[g][2 * a][l], v);
                boxes[g][2 * a + 1][l] = fmax(boxes[g][2 * a + 1][l], v);
            }
        }
        Layout {
            x,
            y,
            z,
            idx,
            boxes,
            len,
        }
    }

    /// Number of real (unpadded) points.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Number of `LANES`-point chunks.
    pub fn n_chunks(&self) -> usize {
        self.x.len() / LANES
    }

    /// Coordinates of chunk `c`.
    #[inline(always)]
    pub(crate) fn chunk(&self, c: usize) -> (&[T; LANES], &[T; LANES], &[T; LANES]) {
        let r = c * LANES..(c + 1) * LANES;
        (
            self.x[r.clone()].try_into().unwrap(),
            self.y[r.clone()].try_into().unwrap(),
            self.z[r].try_into().unwrap(),
        )
    }

    /// Original indices of the points of chunk `c`.
    #[inline(always)]
    pub(crate) fn chunk_idx(&self, c: usize) -> &[u32; LANES] {
        self.idx[c * LANES..(c + 1) * LANES].try_into().unwrap()
    }
}

/// Orders `ids` along a Morton (Z-order) curve over the cloud's bounding box, 10 bits per
/// axis: consecutive points are close in space, so each chunk of the layout is compact.
fn spatial_order<T: Real>(ids: &mut [u32], coord: &impl Fn(u32, usize) -> T) {
    if ids.len() <= LANES {
        return;
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in ids.iter() {
        for a in 0..3 {
            let v = coord(i, a).to_f64();
            lo[a] = lo[a].min(v);
            hi[a] = hi[a].max(v);
        }
    }
    let ext = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
    let scale = if ext > 0.0 { 1023.0 / ext } else { 0.0 };
    let mut keys: Vec<u64> = ids
        .iter()
        .map(|&i| {
            let mut code = 0u64;
            for a in 0..3 {
                let cell = ((coord(i, a).to_f64() - lo[a]) * scale) as u64;
                code |= spread_bits(cell.min(1023)) << a;
            }
            (code << 32) | i as u64
        })
        .collect();
    keys.sort_unstable();
    for (id, key) in ids.iter_mut().zip(keys) {
        *id = key as u32;
    }
}

/// Spreads the 10 low bits of `v` to every third bit (bit b goes to bit 3b).
#[inline]
fn spread_bits(v: u64) -> u64 {
    let mut x = v & 0x3ff;
    x = (x | (x << 16)) & 0x0300_00ff;
    x = (x | (x << 8)) & 0x0300_f00f;
    x = (x | (x << 4)) & 0x030c_30c3;
    x = (x | (x << 2)) & 0x0924_9249;
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_bits_interleaves() {
        assert_eq!(spread_bits(0b1011), 0b1_000_001_001);
        assert_eq!(spread_bits(1023).count_ones(), 10);
    }

    #[test]
    fn layout_keeps_every_point_once_and_boxes_contain_their_chunks() {
        let n = 700;
        let pts: Vec<f64> = (0..n * 3)
            .map(|i| ((i * 7919) % 1000) as f64 / 1000.0)
            .collect();
        let mask: Vec<bool> = (0..n).map(|i| i % 5 != 0).collect();
        let l = Layout::new(&pts, Some(&mask));
        assert_eq!(l.len(), 560);
        let mut seen: Vec<u32> = l.idx.iter().copied().filter(|&i| i != u32::MAX).collect();
        seen.sort();
        let want: Vec<u32> = (0..n as u32).filter(|&i| i % 5 != 0).collect();
        assert_eq!(seen, want);
        for c in 0..l.n_chunks() {
            let (x, y, z) = l.chunk(c);
            for s in 0..LANES {
                if l.chunk_idx(c)[s] == u32::MAX {
                    assert!(x[s].is_infinite());
                    continue;
                }
                let b = &l.boxes[c / LANES];
                for (a, v) in [x[s], y[s], z[s]].into_iter().enumerate() {
                    assert!(b[2 * a][c % LANES] <= v && v <= b[2 * a + 1][c % LANES]);
                }
            }
        }
        // Only the last chunk may be partial.
        let pads = l.idx.iter().filter(|&&i| i == u32::MAX).count();
        assert_eq!(pads, l.n_chunks() * LANES - 560);
        assert!(l.idx[..(l.n_chunks() - 1) * LANES]
            .iter()
            .all(|&i| i != u32::MAX));
    }
}
