//! CQL's `tanh`-Gaussian policy head (CORL's `TanhGaussianPolicy` and
//! `ReparameterizedTanhGaussian`) on the actor network's output: per row `2A` values, the mean
//! `μ` and the raw log standard deviation `ρ`; `log σ = clamp(m ρ + c, -20, 2)` with the trained
//! scalars `m` (multiplier) and `c` (offset); a sample `a = tanh(μ + σ ε)` for a standard normal
//! `ε`, and its log density under the `tanh`-transformed Gaussian, as PyTorch's
//! `TransformedDistribution(Normal(μ, σ), TanhTransform())` computes it:
//! `Σ_j [-(x - μ)² / (2σ²) - log σ - log √(2π) - 2 (log 2 - x - softplus(-2x))]`, `x = μ + σε`.

/// CORL's bounds of the log standard deviation.
pub(crate) const LOG_STD_MIN: f32 = -20.0;
pub(crate) const LOG_STD_MAX: f32 = 2.0;

/// `log √(2π)`.
const LOG_SQRT_2PI: f32 = 0.918_938_5;

/// `log(1 + exp(z))` as PyTorch's `softplus` (the input itself above 20).
fn softplus(z: f32) -> f32 {
    if z > 20.0 {
        z
    } else {
        z.exp().ln_1p()
    }
}

/// Samples of the head: per sample row its action and log density, and what the backward
/// needs (`x = μ + σε` is recomputed from them).
#[derive(Default)]
pub(crate) struct Samples {
    /// `rows x A` actions in `(-1, 1)`.
    pub actions: Vec<f32>,
    /// Log density of each row's action.
    pub log_prob: Vec<f32>,
}

/// The head's log standard deviation from a raw output `raw`, and whether the clamp let it
/// through (its gradient passes).
#[inline]
pub(crate) fn log_std(raw: f32, scalars: [f32; 2]) -> (f32, bool) {
    let v = scalars[0] * raw + scalars[1];
    (v.clamp(LOG_STD_MIN, LOG_STD_MAX), (LOG_STD_MIN..=LOG_STD_MAX).contains(&v))
}

/// `k` samples per row of the actor's output `out` (`rows x 2A`) from the standard normals
/// `eps` (`rows·k x A`; sample `i` of row `r` is row `r·k + i`, PyTorch's `repeat_interleave`)
/// into `s`.
pub(crate) fn sample(out: &[f32], a: usize, k: usize, eps: &[f32], scalars: [f32; 2], s: &mut Samples) {
    let rows = out.len() / (2 * a);
    debug_assert_eq!(eps.len(), rows * k * a);
    s.actions.resize(rows * k * a, 0.0);
    s.log_prob.resize(rows * k, 0.0);
    for r in 0..rows {
        let (mean, raw) = out[r * 2 * a..(r + 1) * 2 * a].split_at(a);
        for i in 0..k {
            let row = r * k + i;
            let mut lp = 0f32;
            for j in 0..a {
                let (ls, _) = log_std(raw[j], scalars);
                let std = ls.exp();
                let x = mean[j] + std * eps[row * a + j];
                let d = x - mean[j];
                lp += -(d * d) / (2.0 * std * std) - ls - LOG_SQRT_2PI;
                lp -= 2.0 * (std::f32::consts::LN_2 - x - softplus(-2.0 * x));
                s.actions[row * a + j] = x.tanh();
            }
            s.log_prob[row] = lp;
        }
    }
}

/// The backward of one sample per row ([`sample`] with `k = 1`) of a loss with gradients
/// `g_action` (`rows x A`) with respect to the actions and `g_log_prob` (the same for every row)
/// with respect to the log densities: the gradient of the actor's output into `d_out` (`rows x
/// 2A`), and the scalars' gradients (summed over rows) returned.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    out: &[f32],
    a: usize,
    eps: &[f32],
    scalars: [f32; 2],
    s: &Samples,
    g_action: &[f32],
    g_log_prob: f32,
    d_out: &mut Vec<f32>,
) -> [f32; 2] {
    let rows = out.len() / (2 * a);
    d_out.resize(rows * 2 * a, 0.0);
    let mut g_scalars = [0f32; 2];
    for r in 0..rows {
        let (mean_raw, d) = (&out[r * 2 * a..(r + 1) * 2 * a], &mut d_out[r * 2 * a..(r + 1) * 2 * a]);
        for j in 0..a {
            let i = r * a + j;
            let act = s.actions[i];
            let (ls, passes) = log_std(mean_raw[a + j], scalars);
            // dL/dx, through tanh and the log-determinant term (whose derivative is 2 tanh x);
            // the Gaussian term's dependence on x and μ cancels, as x - μ = σε.
            let dx = g_action[i] * (1.0 - act * act) + g_log_prob * 2.0 * act;
            d[j] = dx;
            // dL/dlog σ: through x = μ + σε, and -log σ (the quadratic term is -ε²/2).
            let dls = if passes { dx * ls.exp() * eps[i] - g_log_prob } else { 0.0 };
            d[a + j] = dls * scalars[0];
            g_scalars[0] += dls * mean_raw[a + j];
            g_scalars[1] += dls;
        }
    }
    g_scalars
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The log density equals the change-of-variables formula `N(x; μ, σ) / Π (1 - tanh² x)`,
    /// and the backward equals central differences of `Σ (w · a) + c · log π`.
    #[test]
    fn log_density_and_backward_match_their_definitions() {
        let (a, scalars) = (2, [0.9f32, -0.7]);
        let out = [0.3f32, -0.4, 0.2, -1.1, -0.6, 0.8, 1.5, 0.1];
        let eps = [0.5f32, -1.2, 0.3, 0.9];
        let mut s = Samples::default();
        sample(&out, a, 1, &eps, scalars, &mut s);
        for r in 0..2 {
            let mut want = 0f64;
            for j in 0..a {
                let (mu, raw) = (out[r * 4 + j] as f64, out[r * 4 + a + j] as f64);
                let ls = scalars[0] as f64 * raw + scalars[1] as f64;
                let x = mu + ls.exp() * eps[r * a + j] as f64;
                let normal = -0.5 * ((x - mu) / ls.exp()).powi(2) - ls - 0.5 * std::f64::consts::TAU.ln();
                want += normal - (1.0 - x.tanh().powi(2)).ln();
            }
            assert!((s.log_prob[r] as f64 - want).abs() < 1e-5, "row {r}: {} vs {want}", s.log_prob[r]);
        }
        let w = [0.7f32, -0.3, 1.1, 0.4];
        let c = 0.25f32;
        let loss = |out: &[f32], scalars: [f32; 2]| {
            let mut s = Samples::default();
            sample(out, a, 1, &eps, scalars, &mut s);
            let la: f64 = s.actions.iter().zip(&w).map(|(x, w)| (x * w) as f64).sum();
            la + c as f64 * s.log_prob.iter().map(|&v| v as f64).sum::<f64>()
        };
        let mut d_out = Vec::new();
        let g_s = backward(&out, a, &eps, scalars, &s, &w, c, &mut d_out);
        let h = 1e-3f32;
        for i in 0..out.len() {
            let (mut up, mut down) = (out, out);
            up[i] += h;
            down[i] -= h;
            let fd = (loss(&up, scalars) - loss(&down, scalars)) / (2.0 * h as f64);
            assert!((d_out[i] as f64 - fd).abs() < 2e-3, "output {i}: {} vs {fd}", d_out[i]);
        }
        for k in 0..2 {
            let (mut up, mut down) = (scalars, scalars);
            up[k] += h;
            down[k] -= h;
            let fd = (loss(&out, up) - loss(&out, down)) / (2.0 * h as f64);
            assert!((g_s[k] as f64 - fd).abs() < 2e-3, "scalar {k}: {} vs {fd}", g_s[k]);
        }
    }
}
