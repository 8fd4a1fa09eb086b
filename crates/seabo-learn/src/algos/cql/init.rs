//! CQL's initialisation, as CORL's `init_module_weights`: the critics orthogonal (PyTorch's
//! `nn.init.orthogonal_`: gain √2 on the hidden layers, 1e-2 on the output layer, biases 0);
//! the actor with PyTorch's default `nn.Linear` hidden layers and a Xavier-uniform output layer
//! of gain 1e-2 with bias 0.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::nets::deep_mlp::DeepMlp;
use crate::nets::noise::standard_normals;

/// The actor network (`dims`: input, hidden width, output, hidden layers).
pub(crate) fn actor(rng: &mut ChaCha8Rng, dims: [usize; 4]) -> DeepMlp {
    let [input, hidden, output, depth] = dims;
    let mut m = DeepMlp::zeros(input, hidden, output, depth, false);
    for l in 0..depth {
        let bound = 1.0 / (m.fan_in(l) as f64).sqrt();
        let layer = m.layer_mut(l);
        for x in layer.w.iter_mut().chain(layer.b.iter_mut()) {
            *x = rng.random_range(-bound..bound) as f32;
        }
    }
    let bound = 1e-2 * (6.0 / (hidden + output) as f64).sqrt();
    m.layer_mut(depth).w.iter_mut().for_each(|x| *x = rng.random_range(-bound..bound) as f32);
    m
}

/// A critic network (`dims` as [`actor`]'s).
pub(crate) fn critic(rng: &mut ChaCha8Rng, dims: [usize; 4]) -> DeepMlp {
    let [input, hidden, output, depth] = dims;
    let mut m = DeepMlp::zeros(input, hidden, output, depth, false);
    for l in 0..=depth {
        let gain = if l < depth { std::f64::consts::SQRT_2 } else { 1e-2 };
        let (i, o) = (m.fan_in(l), m.fan_out(l));
        let w = orthogonal(rng, i, o, gain);
        m.layer_mut(l).w.copy_from_slice(&w);
    }
    m
}

/// A `rows x cols` row-major matrix of Gaussian entries made orthogonal (orthonormal columns
/// when `rows >= cols`, else orthonormal rows; by Gram-Schmidt, which gives the `Q` of a QR
/// decomposition with a positive diagonal, as PyTorch's sign correction does), times `gain`.
fn orthogonal(rng: &mut ChaCha8Rng, rows: usize, cols: usize, gain: f64) -> Vec<f32> {
    let (n, k) = (rows.max(cols), rows.min(cols));
    // `k` vectors of length `n`, one per column (or row) to make orthonormal.
    let g = standard_normals(rng, n * k);
    let mut q: Vec<Vec<f64>> = g.chunks_exact(n).map(<[f64]>::to_vec).collect();
    for j in 0..k {
        for p in 0..j {
            let dot: f64 = q[j].iter().zip(&q[p]).map(|(a, b)| a * b).sum();
            let (head, tail) = q.split_at_mut(j);
            tail[0].iter_mut().zip(&head[p]).for_each(|(a, b)| *a -= dot * b);
        }
        let norm = q[j].iter().map(|a| a * a).sum::<f64>().sqrt();
        q[j].iter_mut().for_each(|a| *a /= norm);
    }
    let mut out = vec![0f32; rows * cols];
    for (j, v) in q.iter().enumerate() {
        for (i, &x) in v.iter().enumerate() {
            let (r, c) = if rows >= cols { (i, j) } else { (j, i) };
            out[r * cols + c] = (gain * x) as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Orthogonal weights have `WᵀW = gain² I` (tall) or `WWᵀ = gain² I` (wide).
    #[test]
    fn orthogonal_weights_are_orthogonal_with_their_gain() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for (rows, cols, gain) in [(7, 3, 2f64.sqrt()), (3, 7, 1.0), (5, 5, 0.01), (9, 1, 0.01)] {
            let w = orthogonal(&mut rng, rows, cols, gain);
            let (k, tall) = (rows.min(cols), rows >= cols);
            for a in 0..k {
                for b in 0..k {
                    let dot: f64 = if tall {
                        (0..rows).map(|r| (w[r * cols + a] * w[r * cols + b]) as f64).sum()
                    } else {
                        (0..cols).map(|c| (w[a * cols + c] * w[b * cols + c]) as f64).sum()
                    };
                    let want = if a == b { gain * gain } else { 0.0 };
                    assert!((dot - want).abs() < 1e-5 * (1.0 + gain * gain), "{rows}x{cols} ({a}, {b}): {dot}");
                }
            }
        }
        let c = critic(&mut rng, [5, 8, 1, 2]);
        assert!(c.t.iter().skip(1).step_by(2).all(|b| b.iter().all(|&x| x == 0.0)), "critic biases are 0");
        let a = actor(&mut rng, [5, 8, 4, 2]);
        assert!(a.b(2).iter().all(|&x| x == 0.0) && a.b(0).iter().any(|&x| x != 0.0));
        assert!(a.w(2).iter().all(|x| x.abs() <= 1e-2 * (6.0f32 / 12.0).sqrt()));
    }
}
