//! The labellers a run can take its rewards from: every kernel labeller of
//! [`seabo_core::labeller`] (SEABO, OTR, PWIL, UDS), and the trained ones, which need the
//! learners' networks (ORIL).

pub mod oril;

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::Value;

use std::sync::Arc;

pub use oril::{OrilConfig, OrilTrainer};
use seabo_core::{LabellerAbout, LabellerConfig, SeaboConfig};

/// The trained labeller's name.
const ORIL: &str = "oril";
use seabo_data::LabellerSpec;

/// A run's labeller, with its hyper-parameters; as JSON, `{"name": "otr", ...}` like
/// [`LabellerConfig`].
#[derive(Clone, Debug, PartialEq)]
pub enum RunLabeller {
    /// A labeller of the kernel.
    Kernel(LabellerConfig),
    /// ORIL: a discriminator trained on the expert against the data.
    Oril(OrilConfig),
}

impl Default for RunLabeller {
    fn default() -> Self {
        Self::Kernel(LabellerConfig::default())
    }
}

impl RunLabeller {
    /// Every labeller's name, the kernel's ([`LabellerConfig::NAMES`]) and then the trained ones.
    pub const NAMES: [&'static str; LabellerConfig::NAMES.len() + 1] = {
        let mut names = [ORIL; LabellerConfig::NAMES.len() + 1];
        let mut i = 0;
        while i < LabellerConfig::NAMES.len() {
            names[i] = LabellerConfig::NAMES[i];
            i += 1;
        }
        names
    };

    /// The registry's facts about the labeller called `name` (a registered one).
    pub fn about(name: &str) -> LabellerAbout {
        if name == ORIL {
            return LabellerAbout {
                display_name: "ORIL",
                summary: "a positive-unlabeled discriminator, Zolna et al. 2020",
                offline_only: Some("its discriminator is trained on a dataset against the expert"),
                like_dataset_rewards: false,
            };
        }
        LabellerConfig::about(name).unwrap_or_else(|| panic!("{name} is not a registered labeller"))
    }

    /// Every labeller's named options ([`seabo_core::LabellerKind::OPTIONS`]).
    pub fn options() -> impl Iterator<Item = &'static seabo_core::OptionSpec> {
        LabellerConfig::options()
    }

    /// The labeller's name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Kernel(c) => c.name(),
            Self::Oril(_) => ORIL,
        }
    }

    /// The name in titles and summaries.
    pub fn display_name(&self) -> &'static str {
        match self {
            Self::Kernel(c) => c.display_name(),
            Self::Oril(_) => Self::about(ORIL).display_name,
        }
    }

    /// The labeller called `name` with its defaults (SEABO's: `seabo`).
    pub fn defaults(name: &str, seabo: &SeaboConfig) -> std::result::Result<Self, String> {
        Self::from_value(serde_json::json!({ "name": name }), seabo)
    }

    /// A labeller from its table (with its `name`); SEABO's fields over `seabo`.
    pub fn from_value(mut v: Value, seabo: &SeaboConfig) -> std::result::Result<Self, String> {
        let name = v.get("name").and_then(Value::as_str).unwrap_or("seabo").to_string();
        if !Self::NAMES.contains(&name.as_str()) {
            return Err(format!("unknown labeller {name:?}: expected one of {}", Self::NAMES.join(", ")));
        }
        let m = v.as_object_mut().ok_or("a labeller must be a table")?;
        m.remove("name");
        let table = Value::Object(std::mem::take(m));
        let path = |e: serde_path_to_error::Error<serde_json::Error>| format!("{name}.{e}");
        Ok(match name.as_str() {
            ORIL => Self::Oril(serde_path_to_error::deserialize(table).map_err(path)?),
            "seabo" => {
                let mut base = serde_json::to_value(seabo).expect("SeaboConfig serialises");
                if let (Some(b), Value::Object(t)) = (base.as_object_mut(), table) {
                    b.extend(t);
                }
                Self::Kernel(LabellerConfig::Seabo(serde_path_to_error::deserialize(base).map_err(path)?))
            }
            _ => {
                let mut track = serde_path_to_error::Track::new();
                let de = serde_path_to_error::Deserializer::new(table, &mut track);
                let parsed = LabellerConfig::deserialize_named(&name, de);
                Self::Kernel(parsed.map_err(|e| format!("{name}.{}: {e}", track.path()))?)
            }
        })
    }

    /// The table of its fields (without the name).
    pub fn fields(&self) -> Value {
        let mut v = match self {
            Self::Kernel(c) => serde_json::to_value(c),
            Self::Oril(c) => serde_json::to_value(c),
        }
        .expect("a labeller config serialises");
        if let Some(m) = v.as_object_mut() {
            m.remove("name");
        }
        v
    }

    /// The labeller of seabo-data's relabel pipeline: a kernel one, or ORIL trained from `seed`.
    pub fn spec(&self, seed: u64) -> crate::error::Result<LabellerSpec> {
        Ok(match self {
            Self::Kernel(c) => LabellerSpec::Kernel(c.clone()),
            Self::Oril(c) => LabellerSpec::Trained(Arc::new(OrilTrainer::new(c.clone(), seed)?)),
        })
    }

    /// Checks every hyper-parameter's range.
    pub fn validate(&self) -> crate::error::Result<()> {
        match self {
            Self::Kernel(c) => Ok(c.validate()?),
            Self::Oril(c) => c.validate(),
        }
    }
}

impl Serialize for RunLabeller {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut v = self.fields();
        if let Some(m) = v.as_object_mut() {
            m.insert("name".into(), Value::String(self.name().into()));
        }
        v.serialize(s)
    }
}

impl<'de> Deserialize<'de> for RunLabeller {
    /// `{"name": ..., fields}`, or (a run of an earlier seabo) a bare SEABO config.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let mut v = Value::deserialize(d)?;
        if let Some(m) = v.as_object_mut() {
            m.entry("name").or_insert_with(|| Value::String("seabo".into())); // a bare SEABO config
        }
        Self::from_value(v, &SeaboConfig::default()).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_labeller_round_trips_and_an_old_seabo_config_still_reads() {
        for name in RunLabeller::NAMES {
            let l = RunLabeller::defaults(name, &SeaboConfig::default()).unwrap();
            assert_eq!(l.name(), name);
            let back: RunLabeller = serde_json::from_value(serde_json::to_value(&l).unwrap()).unwrap();
            assert_eq!(back, l);
        }
        let old: RunLabeller = serde_json::from_value(serde_json::json!({ "alpha": 2.0, "beta": 0.5 })).unwrap();
        assert_eq!(old, RunLabeller::Kernel(LabellerConfig::Seabo(SeaboConfig { alpha: 2.0, ..Default::default() })));
        let e = RunLabeller::defaults("gail", &SeaboConfig::default()).unwrap_err();
        assert!(e.contains("unknown labeller"), "{e}");
        let e = RunLabeller::from_value(serde_json::json!({"name": "otr", "epsilon": "x"}), &SeaboConfig::default());
        assert!(e.unwrap_err().starts_with("otr.epsilon"));
    }
}
