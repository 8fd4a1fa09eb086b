//! The random numbers of an update, reproducible without saved state: the target policy
//! smoothing noise of TD3+BC and ReBRAC, and the standard normals it is made of.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The clipped target policy smoothing noise `clamp(σ ε, -c, c)` of update `step`, `n` values:
/// standard normals (Box-Muller) from a ChaCha8 stream keyed by `(seed, step)`.
pub(crate) fn target_noise(seed: u64, step: u64, n: usize, sigma: f64, clip: f64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7d3b_c0de_5eab_0001);
    rng.set_stream(step);
    standard_normals(&mut rng, n).into_iter().map(|z| (sigma * z).clamp(-clip, clip) as f32).collect()
}

/// `n` standard normals from `rng` (Box-Muller, two per pair of uniforms).
pub(crate) fn standard_normals(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        // u1 in (0, 1], so the log is finite.
        let u1 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        out.push(r * c);
        out.push(r * s);
    }
    out.truncate(n);
    out
}
