//! The learners, one folder each (its config, agent, fused CPU gradients and burn reference),
//! over the parts they share (`actor_critic`, `checks`), and the registry through which the
//! trainer, checkpoints and the run pipeline reach them.
//!
//! A learner is its folder, its `pub mod` line and one line in `registry!` below: its config
//! table's name (the field of [`LearnerTables`], as config files spell it) and type. Its
//! folder's `mod.rs` holds its [`LearnerEntry`] (`ENTRY`), its [`Algo`] constant and its
//! [`crate::learner::LearnerConfig`] implementation.

pub mod actor_critic;
pub mod bc;
pub(crate) mod checks;
pub mod cql;
pub mod demodice;
pub mod dt;
pub mod iql;
pub mod lobsdice;
pub mod rebrac;
pub mod smodice;
pub mod td3bc;
pub mod td7;

use serde::de::{DeserializeSeed, Error as _, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::learner::{Algo, LearnerConfig, LearnerEntry};

/// The registry from one line per learner, `table: module::Config`: [`LEARNERS`] (each
/// module's `ENTRY`), and [`LearnerTables`], one typed field per learner, read with errors
/// that name the table and field (`iql.expectile: ...`).
macro_rules! registry {
    ($($table:ident: $config:ty),* $(,)?) => {
        /// Every learner, in the order of help texts; the first is the default algorithm.
        pub const LEARNERS: &[&LearnerEntry] = &[$(&$table::ENTRY),*];

        /// Every learner's hyper-parameters, one table each, named as the learner
        /// ([`LEARNERS`]); a run uses its algorithm's ([`crate::config::TrainConfig::learner`]).
        #[derive(Clone, Debug, Default, PartialEq, Serialize)]
        pub struct LearnerTables {
            $(#[doc = concat!("The `", stringify!($table), "` learner's hyper-parameters.")]
            pub $table: $config,)*
        }

        impl LearnerTables {
            /// The table of the learner called `name`.
            pub fn table(&self, name: &str) -> Option<&dyn LearnerConfig> {
                match name {
                    $(stringify!($table) => Some(&self.$table),)*
                    _ => None,
                }
            }
        }

        impl<'de> Visitor<'de> for TablesVisitor {
            type Value = LearnerTables;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("the learners' tables")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<LearnerTables, A::Error> {
                let mut tables = LearnerTables::default();
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        $(stringify!($table) => {
                            tables.$table = map.next_value_seed(Table(stringify!($table), std::marker::PhantomData))?
                        })*
                        other => return Err(A::Error::unknown_field(other, &Algo::NAMES)),
                    }
                }
                Ok(tables)
            }
        }
    };
}

registry! {
    iql: iql::IqlConfig,
    td3bc: td3bc::Td3BcConfig,
    bc: bc::BcConfig,
    rebrac: rebrac::RebracConfig,
    cql: cql::CqlConfig,
    demodice: demodice::DemodiceConfig,
    lobsdice: lobsdice::LobsdiceConfig,
    td7: td7::Td7Config,
    smodice: smodice::SmodiceConfig,
    dt: dt::DtConfig,
}

struct TablesVisitor;

/// Reads table `.0`, prefixing the path of a bad field to the error (`iql.expectile: ...`).
struct Table<T>(&'static str, std::marker::PhantomData<T>);

impl<'de, T: Deserialize<'de>> DeserializeSeed<'de> for Table<T> {
    type Value = T;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<T, D::Error> {
        serde_path_to_error::deserialize(d).map_err(|e| {
            let path = e.path().to_string();
            let at = if path == "." { String::new() } else { format!(".{path}") };
            D::Error::custom(format!("{}{at}: {}", self.0, e.inner()))
        })
    }
}

impl<'de> Deserialize<'de> for LearnerTables {
    /// Only the learners' tables: inside [`crate::config::TrainConfig`] the other fields are
    /// the config's own.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_struct("LearnerTables", &Algo::NAMES, TablesVisitor)
    }
}

impl Algo {
    /// Every algorithm's name, as the command line and config files spell it.
    pub const NAMES: [&'static str; LEARNERS.len()] = {
        let mut names = [""; LEARNERS.len()];
        let mut i = 0;
        while i < names.len() {
            names[i] = LEARNERS[i].name;
            i += 1;
        }
        names
    };

    /// The registered algorithm called `name`.
    pub fn named(name: &str) -> Option<Algo> {
        LEARNERS.iter().copied().find(|e| e.name == name).map(Algo)
    }

    /// The config table holding the algorithm called `name`'s hyper-parameters (the default
    /// algorithm's for a name not registered).
    pub fn table_of(name: &str) -> &'static str {
        Algo::named(name).unwrap_or_default().name()
    }

    /// Position in [`LEARNERS`].
    fn index(self) -> usize {
        LEARNERS.iter().position(|e| *e == self.0).expect("an Algo is a registered learner")
    }
}

impl Default for Algo {
    /// The first registered learner.
    fn default() -> Self {
        Algo(LEARNERS[0])
    }
}

impl PartialOrd for Algo {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Algo {
    /// The registry's order.
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.index().cmp(&other.index())
    }
}

impl std::str::FromStr for Algo {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Algo::named(s).ok_or_else(|| format!("{s:?}: expected one of {}", Algo::NAMES.join(", ")))
    }
}

impl Serialize for Algo {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Algo {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Algo::named(&name).ok_or_else(|| D::Error::unknown_variant(&name, &Algo::NAMES))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_learner_has_one_name_and_its_table() {
        let tables = LearnerTables::default();
        for (i, e) in LEARNERS.iter().enumerate() {
            assert!(tables.table(e.name).is_some(), "{} has no table", e.name);
            assert_eq!(LEARNERS.iter().filter(|o| o.name == e.name).count(), 1, "{} twice", e.name);
            let algo: Algo = e.name.parse().unwrap();
            assert_eq!((algo.index(), Algo::table_of(e.name), algo.display_name()), (i, e.name, e.display_name));
        }
        let fields = serde_json::to_value(&tables).unwrap();
        assert_eq!(fields.as_object().unwrap().len(), LEARNERS.len(), "one table per learner");
        assert!(tables.table("sac").is_none());
        let e = "sac".parse::<Algo>().unwrap_err();
        assert!(e.contains("expected one of iql, td3bc"), "{e}");
    }
}
