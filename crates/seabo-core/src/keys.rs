//! Building search keys `(s, a, s')`, `(s, a)` or `(s, s')` from transitions.

use crate::config::KeyMode;
use crate::error::{Result, SeaboError};

/// Row-major transitions: `observations` and `next_observations` are `n x obs_dim`,
/// `actions` is `n x action_dim` (it may be empty in [`KeyMode::Ss`], which ignores actions).
#[derive(Debug, Clone, Copy)]
pub struct Transitions<'a> {
    /// `n x obs_dim`, row-major.
    pub observations: &'a [f64],
    /// `n x action_dim`, row-major.
    pub actions: &'a [f64],
    /// `n x obs_dim`, row-major.
    pub next_observations: &'a [f64],
    /// Width of one observation.
    pub obs_dim: usize,
    /// Width of one action (`|A|` in the reward).
    pub action_dim: usize,
}

impl<'a> Transitions<'a> {
    /// Number of transitions, after checking that the three arrays agree.
    pub fn len(&self, mode: KeyMode) -> Result<usize> {
        if self.obs_dim == 0 {
            return Err(SeaboError::Shape("observations have zero columns".into()));
        }
        let rows = |buf: &[f64], width: usize, what: &str| -> Result<usize> {
            if width == 0 || buf.len() % width != 0 {
                return Err(SeaboError::Shape(format!(
                    "{what} hold {} values, which is not a whole number of rows of width {width}",
                    buf.len()
                )));
            }
            Ok(buf.len() / width)
        };
        let n = rows(self.observations, self.obs_dim, "observations")?;
        let n_next = rows(self.next_observations, self.obs_dim, "next_observations")?;
        if n_next != n {
            return Err(SeaboError::Shape(format!("{n} observations but {n_next} next_observations")));
        }
        let actions_needed = mode != KeyMode::Ss || !self.actions.is_empty();
        if actions_needed {
            let n_act = rows(self.actions, self.action_dim, "actions")?;
            if n_act != n {
                return Err(SeaboError::Shape(format!("{n} observations but {n_act} actions")));
            }
        }
        Ok(n)
    }
}

/// Width of a key for the given mode.
pub fn key_width(mode: KeyMode, obs_dim: usize, action_dim: usize) -> usize {
    match mode {
        KeyMode::Sas => 2 * obs_dim + action_dim,
        KeyMode::Sa => obs_dim + action_dim,
        KeyMode::Ss => 2 * obs_dim,
    }
}

/// Concatenates each transition's parts into one row-major key matrix (`n x key_width`).
///
/// ```
/// use seabo_core::{build_keys, KeyMode, Transitions};
/// let t = Transitions { observations: &[1.0, 2.0], actions: &[9.0], next_observations: &[3.0, 4.0], obs_dim: 2, action_dim: 1 };
/// assert_eq!(build_keys(KeyMode::Sas, &t).unwrap(), vec![1.0, 2.0, 9.0, 3.0, 4.0]);
/// assert_eq!(build_keys(KeyMode::Ss, &t).unwrap(), vec![1.0, 2.0, 3.0, 4.0]);
/// ```
pub fn build_keys(mode: KeyMode, t: &Transitions<'_>) -> Result<Vec<f64>> {
    let n = t.len(mode)?;
    let mut keys = Vec::with_capacity(n * key_width(mode, t.obs_dim, t.action_dim));
    append_keys(mode, t, 0..n, &mut keys);
    Ok(keys)
}

/// Which transition array (its name in errors, `expert ...` for an expert's), and which of its
/// columns, column `col` of an [`append_keys`] key comes from.
pub(crate) fn key_source(mode: KeyMode, t: &Transitions<'_>, col: usize, expert: bool) -> (&'static str, usize) {
    let (od, ad) = (t.obs_dim, t.action_dim);
    let (array, col) = match mode {
        _ if col < od => (0, col),
        KeyMode::Ss => (2, col - od),
        _ if col < od + ad => (1, col - od),
        _ => (2, col - od - ad),
    };
    let names = if expert {
        ["expert observations", "expert actions", "expert next_observations"]
    } else {
        ["observations", "actions", "next_observations"]
    };
    (names[array], col)
}

/// Appends the keys of transitions `rows` to `out` (`t` already checked by [`Transitions::len`]).
pub(crate) fn append_keys(mode: KeyMode, t: &Transitions<'_>, rows: std::ops::Range<usize>, out: &mut Vec<f64>) {
    let (od, ad) = (t.obs_dim, t.action_dim);
    for i in rows {
        out.extend_from_slice(&t.observations[i * od..(i + 1) * od]);
        if mode != KeyMode::Ss {
            out.extend_from_slice(&t.actions[i * ad..(i + 1) * ad]);
        }
        if mode != KeyMode::Sa {
            out.extend_from_slice(&t.next_observations[i * od..(i + 1) * od]);
        }
    }
}
