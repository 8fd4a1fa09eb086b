//! LobsDICE (Kim et al., NeurIPS 2022, "LobsDICE: Offline Learning from Observation via
//! Stationary Distribution Correction Estimation"): the state-only imitation baseline of the SEABO
//! paper's Table 5, with its authors' defaults (`geon-hyeong/imitation-dice`, `lobsdice.py`,
//! `config/lfo_default_config.py`: `closed_form_mu`, no `state_matching`).
//!
//! It is DemoDICE's update ([`crate::algos::demodice`]) with the cost on the expert's state
//! transitions `(s, s')` instead of its `(s, a)`: the expert's actions are never read. With the
//! authors' closed-form `μ`, the `μ` network of `lobsdice.py` enters no loss but its own gradient
//! penalty, so it changes neither the cost, the value nor the policy; it is left out, and the
//! logged `nu_loss` is the authors' `nu_mu_loss` less the constant `log B` and `μ`'s penalty.

use serde::{Deserialize, Deserializer, Serialize};

use crate::algos::demodice::{DemodiceAgent, DemodiceConfig};
use crate::dataset::OfflineDataset;
use crate::error::Result;
use crate::learner::{Algo, Learner, LearnerConfig, LearnerData, LearnerEntry};
use crate::nets::host::ObsNorm;

/// LobsDICE in the registry ([`crate::algos::LEARNERS`]): it learns from the expert's states.
pub const ENTRY: LearnerEntry = LearnerEntry::new(
    "lobsdice",
    "LobsDICE",
    "offline imitation of the expert's state transitions (no expert actions), Kim et al. 2022",
)
.data(LearnerData::Demonstrations);

impl Algo {
    /// LobsDICE.
    #[allow(non_upper_case_globals)]
    pub const Lobsdice: Algo = Algo(&ENTRY);
}

/// LobsDICE's hyper-parameters: DemoDICE's fields, with the cost on `(s, s')`
/// (`cost_key = "ss"`); the authors' other defaults are DemoDICE's.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(transparent)]
pub struct LobsdiceConfig(pub DemodiceConfig);

impl Default for LobsdiceConfig {
    fn default() -> Self {
        Self(DemodiceConfig { cost_key: seabo_core::KeyMode::Ss, ..DemodiceConfig::default() })
    }
}

impl<'de> Deserialize<'de> for LobsdiceConfig {
    /// The given fields over LobsDICE's defaults (not DemoDICE's).
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        use serde::de::Error;
        let given = serde_json::Value::deserialize(d)?;
        let serde_json::Value::Object(given) = given else {
            return Err(D::Error::custom(format!("expected a table of LobsDICE's fields, got {given}")));
        };
        let mut fields = serde_json::to_value(Self::default()).map_err(D::Error::custom)?;
        fields.as_object_mut().expect("a config is a table").extend(given);
        serde_json::from_value(fields).map(Self).map_err(D::Error::custom)
    }
}

impl LearnerConfig for LobsdiceConfig {
    fn validate(&self) -> Result<()> {
        self.0.validate_as("lobsdice")
    }
    fn batch_size(&self) -> usize {
        self.0.batch_size
    }
    fn obs_norm(&self, dataset: &OfflineDataset) -> Result<ObsNorm> {
        self.0.obs_norm(dataset)
    }
    fn build(&self, obs_dim: usize, action_dim: usize, _total_steps: u64, seed: u64) -> Result<Box<dyn Learner>> {
        self.validate()?;
        Ok(Box::new(DemodiceAgent::new(self.0.clone(), obs_dim, action_dim, seed)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algos::LearnerTables;

    /// Its table reads over its own defaults (the cost on `(s, s')`), names itself in errors,
    /// and builds DemoDICE's agent with a cost of `2 · obs` inputs.
    #[test]
    fn lobsdice_is_demodice_on_state_transitions() {
        let tables: LearnerTables = serde_json::from_str(r#"{"lobsdice": {"alpha": 0.5}}"#).unwrap();
        assert_eq!(tables.lobsdice.0.cost_key, seabo_core::KeyMode::Ss);
        assert_eq!(tables.lobsdice.0.alpha, 0.5);
        assert_eq!(tables.demodice.cost_key, seabo_core::KeyMode::Sa);
        let e = serde_json::from_str::<LearnerTables>(r#"{"lobsdice": {"alpah": 0.5}}"#).unwrap_err().to_string();
        assert!(e.contains("lobsdice") && e.contains("alpah"), "{e}");
        let bad = LobsdiceConfig(DemodiceConfig { discount: 2.0, ..LobsdiceConfig::default().0 });
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("lobsdice: discount"), "{e}");
        let learner = LobsdiceConfig::default().build(11, 3, 10, 0).unwrap();
        let cost = learner.export().into_iter().find(|t| t.name == "cost.0.weight").unwrap();
        assert_eq!(cost.shape, vec![256, 22]);
    }
}
