//! The run's options ([`options`]: each declared once, beside the config it sets) and the one
//! place where they are merged into the configuration ([`merge`]).
//!
//! An option is a name (`seabo train --expectile`, `seabo.train(expectile=...)`) for one or
//! more dotted paths into the run's configuration document: the [`TrainConfig`] fields
//! (`steps`, `iql.expectile`, `eval.every`, ...) plus `seabo.*`, the SEABO kernel's
//! [`SeaboConfig`] and `seabo.key_leaves`, the observation leaves of its key ([`KeyLeaves`]),
//! and `labeller` with one table per other labeller (`otr.*`, `pwil.*`, `uds.*`, `oril.*`).
//! `--set PATH=VALUE` reaches any path, in every subcommand. Defaults are never written here:
//! the help texts read them from the types' `Default` ([`default_text`]).

use serde_json::{Map, Value};

use seabo_core::SeaboConfig;
use seabo_data::KeyLeaves;

use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use crate::labellers::RunLabeller;

pub use seabo_core::options::{OptionKind, OptionSpec, ValueType};

const fn opt(name: &'static str, paths: &'static [&'static str], ty: ValueType, help: &'static str) -> OptionSpec {
    OptionSpec::value(name, paths, ty, help)
}

/// The options of a run that are not one learner's or one labeller's: steps, evaluation,
/// logging, and the hyper-parameters of every learner that has the field (`{algo}.*`).
const RUN_OPTIONS: &[OptionSpec] = &[
    opt("steps", &["steps"], ValueType::Count, "Gradient steps"),
    opt("seed", &["seed"], ValueType::Count, "Seed of initialisation, minibatches and evaluation episodes"),
    opt("eval_every", &["eval.every"], ValueType::Count, "Evaluate every N steps (0: only at the end)"),
    opt("eval_episodes", &["eval.episodes"], ValueType::Count, "Episodes per evaluation"),
    opt("lockstep", &["eval.lockstep"], ValueType::OptionalCount, "Evaluation episodes run in lockstep as one policy batch (none: all)"),
    opt("eval_obs_noise", &["eval.obs_noise"], ValueType::Number, "Std of Gaussian noise added to the observations the policy sees in evaluation"),
    OptionSpec::switch("tensorboard", &["tensorboard"], "Also write TensorBoard event files into RUN_DIR/tensorboard (needs tensorboardX: pip install 'seabo[logging]')"),
    opt("wandb", &["wandb"], ValueType::Text, "Also log to this Weights & Biases project (needs wandb; WANDB_MODE=offline works without network)"),
    opt("checkpoint_every", &["checkpoint_every"], ValueType::Count, "Checkpoint every N steps (0: only at the end)"),
    opt("log_every", &["log_every"], ValueType::Count, "Average and log training losses every N steps"),
    OptionSpec::switch("normalize_states", &["{algo}.normalize_states"], "Normalise observations with the dataset's mean and std"),
    opt("reward_scaling", &["reward.{rewards}_scaling"], ValueType::Choice(&["none", "locomotion", "antmaze", "times100"]), "Scaling of the training rewards: none, locomotion (IQL: r * 1000 / return spread), antmaze (IQL: r - 1) or times100 (ReBRAC's AntMaze: r * 100) (unset: the preset's for the learner, else the learner's own: IQL locomotion for true rewards, none for SEABO's)"),
    opt("batch_size", &["{algo}.batch_size"], ValueType::Count, "Minibatch size"),
    opt("hidden_size", &["{algo}.hidden_size", "{algo}.embed_dim"], ValueType::Count, "Width of the hidden layers of every network (the Decision Transformer's embed_dim)"),
    opt("discount", &["{algo}.discount"], ValueType::Number, "Discount"),
    opt("tau", &["{algo}.tau"], ValueType::Number, "Polyak rate of the target networks"),
    opt("lr", &["{algo}.actor_lr", "{algo}.critic_lr", "{algo}.value_lr", "{algo}.encoder_lr", "{algo}.lr", "{algo}.disc_lr"], ValueType::Number, "Learning rate of every Adam optimiser"),
    opt("gradient_backend", &["{algo}.backend"], ValueType::Choice(&crate::backend::GradientBackend::NAMES), "Gradient implementation: fused (hand-written on gemm, the fastest on CPU), burn (burn's autodiff, the reference), wgpu or cuda (burn on a GPU; needs the cargo feature of that name)"),
    opt("policy_noise", &["{algo}.policy_noise"], ValueType::Number, "std of the target policy smoothing noise"),
    opt("noise_clip", &["{algo}.noise_clip"], ValueType::Number, "clip of the smoothing noise"),
    opt("policy_delay", &["{algo}.policy_delay"], ValueType::Count, "critic updates per actor and target update"),
];

/// The option naming the run's learner; its help lists the registry's.
const ALGO: &str = "algo";

/// Every named option of a run, in the order of `--help`: `algo`, the run's own, each
/// learner's ([`crate::learner::LearnerEntry::options`]), then the labelling ones
/// ([`labelling_options`]).
pub fn options() -> &'static [OptionSpec] {
    static ALL: std::sync::OnceLock<Vec<OptionSpec>> = std::sync::OnceLock::new();
    ALL.get_or_init(|| {
        let learners: Vec<String> =
            crate::algos::LEARNERS.iter().map(|e| format!("{} ({})", e.name, e.summary)).collect();
        let algo_help = leak(format!("Learner: {} (docs/learners.md)", learners.join("; ")));
        let labellers: Vec<String> =
            RunLabeller::NAMES.iter().map(|n| format!("{n} ({})", RunLabeller::about(n).summary)).collect();
        let labeller_help = leak(format!(
            "Reward labeller, with an expert: {}. Each one's settings are its own table, `--set \
             LABELLER.FIELD=VALUE` (docs/labellers.md lists them)",
            labellers.join("; ")
        ));
        let mut all = vec![opt(ALGO, &["algo"], ValueType::Choice(&crate::Algo::NAMES), algo_help)];
        all.extend_from_slice(RUN_OPTIONS);
        all.extend(crate::algos::LEARNERS.iter().flat_map(|e| e.options.iter().copied()));
        all.push(opt(LABELLER_PATH, &[LABELLER_PATH], ValueType::Choice(&RunLabeller::NAMES), labeller_help));
        all.extend(RunLabeller::options());
        all.push(opt(
            "key_leaves",
            &[KEY_LEAVES_PATH],
            ValueType::TextOrList,
            "Observation leaves in the key, for Dict / Tuple observations (training sees all): auto (every leaf but \
             a top-level desired_goal: an expert reaches its own goal), all, or a comma list of leaf paths such as \
             observation,achieved_goal (see `seabo info`)",
        ));
        all
    })
}

/// A help text made once, for the life of the process.
fn leak(s: String) -> &'static str {
    Box::leak(s.into_boxed_str())
}

/// The options `seabo annotate` and `seabo info` take: the labeller, each labeller's own,
/// and the key's observation leaves (every option whose paths are a labeller's).
pub fn labelling_options() -> impl Iterator<Item = &'static OptionSpec> {
    options().iter().filter(|o| is_labelling(o))
}

/// Whether every path `o` sets is a labeller's.
fn is_labelling(o: &OptionSpec) -> bool {
    o.paths.iter().all(|p| is_labelling_path(p))
}

/// Whether `path` is the labeller's name or a field of a labeller's table.
fn is_labelling_path(path: &str) -> bool {
    let head = path.split('.').next().unwrap_or("");
    head == LABELLER_PATH || RunLabeller::NAMES.contains(&head)
}

/// Who an option belongs to: the learners or the labeller whose tables it sets (`["iql"]`,
/// `["td3bc", "rebrac"]` for `policy_noise`, `["seabo"]`), empty for an option of every run.
pub fn owners(o: &OptionSpec) -> Vec<&'static str> {
    if o.paths == [KEY_LEAVES_PATH] {
        return Vec::new(); // every labeller's key, though kept in SEABO's table
    }
    let head = o.paths.first().and_then(|p| p.split('.').next()).unwrap_or("");
    if let Some(n) = RunLabeller::NAMES.into_iter().find(|n| *n == head) {
        return vec![n];
    }
    if let Some(n) = crate::Algo::NAMES.into_iter().find(|n| *n == head) {
        return vec![n];
    }
    if head != "{algo}" {
        return Vec::new();
    }
    let doc = default_document();
    let having: Vec<&'static str> = crate::Algo::NAMES
        .into_iter()
        .filter(|a| o.paths.iter().any(|p| lookup(doc, &p.replace("{algo}", a)).is_some()))
        .collect();
    if having.len() == crate::Algo::NAMES.len() {
        Vec::new()
    } else {
        having
    }
}

/// The display names of [`owners`], as `--help` prefixes them (`TD3+BC, ReBRAC`).
fn owner_text(o: &OptionSpec) -> String {
    let names: Vec<&str> = owners(o)
        .into_iter()
        .map(|n| match crate::Algo::named(n) {
            Some(a) => a.display_name(),
            None => RunLabeller::about(n).display_name,
        })
        .collect();
    names.join(", ")
}

/// The config path of the SEABO key's observation leaves (not a [`SeaboConfig`] field: the
/// kernel sees only the chosen columns).
const KEY_LEAVES_PATH: &str = "seabo.key_leaves";

/// Reads a key-leaves value: a string (`auto`, `all`, `observation,achieved_goal`) or a list of
/// leaf paths.
pub fn key_leaves_from(v: &Value) -> std::result::Result<KeyLeaves, String> {
    let text = match v {
        Value::String(s) => s.clone(),
        Value::Array(items) => items
            .iter()
            .map(|i| i.as_str().map(str::to_string).ok_or_else(|| format!("a leaf path must be a string, not {i}")))
            .collect::<std::result::Result<Vec<_>, _>>()?
            .join(","),
        other => return Err(format!("expected a string or a list of leaf paths, not {other}")),
    };
    text.parse().map_err(|e: seabo_data::DataError| e.to_string())
}

/// The option called `name` (`_` or `-`), if any.
pub fn option(name: &str) -> Option<&'static OptionSpec> {
    let name = name.replace('-', "_");
    options().iter().find(|o| o.name == name)
}

/// The config path of the chosen labeller's name.
const LABELLER_PATH: &str = "labeller";

/// [`document`] of every default, built once (the help texts and owners read it).
fn default_document() -> &'static Map<String, Value> {
    static DOC: std::sync::OnceLock<Map<String, Value>> = std::sync::OnceLock::new();
    DOC.get_or_init(|| document(&TrainConfig::default(), &SeaboConfig::default(), &KeyLeaves::default()))
}

/// The configuration document: the train config's fields plus `seabo` (with `key_leaves`),
/// `labeller` (`seabo`) and every other labeller's table at its defaults.
fn document(train: &TrainConfig, seabo: &SeaboConfig, key_leaves: &KeyLeaves) -> Map<String, Value> {
    let mut doc = match serde_json::to_value(train).expect("TrainConfig serialises") {
        Value::Object(m) => m,
        _ => unreachable!("a struct serialises to an object"),
    };
    doc.insert(LABELLER_PATH.into(), Value::String("seabo".into()));
    for name in RunLabeller::NAMES.into_iter().filter(|n| *n != "seabo") {
        let defaults = RunLabeller::defaults(name, seabo).expect("every registered labeller has defaults");
        doc.insert(name.into(), defaults.fields());
    }
    let mut seabo = serde_json::to_value(seabo).expect("SeaboConfig serialises");
    if let Value::Object(m) = &mut seabo {
        m.insert(field(KEY_LEAVES_PATH).into(), Value::String(key_leaves.to_string()));
    }
    doc.insert("seabo".into(), seabo);
    doc
}

/// The last part of a dotted path.
fn field(path: &str) -> &str {
    path.rsplit('.').next().unwrap_or(path)
}

fn lookup<'a>(doc: &'a Map<String, Value>, path: &str) -> Option<&'a Value> {
    let mut parts = path.split('.');
    let mut v = doc.get(parts.next()?)?;
    for p in parts {
        v = v.as_object()?.get(p)?;
    }
    Some(v)
}

fn lookup_mut<'a>(doc: &'a mut Map<String, Value>, path: &str) -> Option<&'a mut Value> {
    let mut parts = path.split('.');
    let mut v = doc.get_mut(parts.next()?)?;
    for p in parts {
        v = v.as_object_mut()?.get_mut(p)?;
    }
    Some(v)
}

/// The paths of `o` in `doc`, with `{algo}` and `{rewards}` filled in.
fn paths_of(o: &OptionSpec, doc: &Map<String, Value>, seabo_rewards: bool) -> Vec<String> {
    let algo = doc.get("algo").and_then(Value::as_str).unwrap_or("iql");
    let table = crate::config::Algo::table_of(algo);
    let rewards = if seabo_rewards { "seabo" } else { "dataset" };
    o.paths
        .iter()
        .map(|p| p.replace("{algo}", table).replace("{rewards}", rewards))
        .filter(|p| lookup(doc, p).is_some())
        .collect()
}

/// Reads a command-line value: JSON when it parses as JSON (numbers, booleans, null), else
/// the text itself as a string.
pub fn parse_value(text: &str) -> Value {
    match serde_json::from_str::<Value>(text) {
        Ok(v @ (Value::Number(_) | Value::Bool(_) | Value::Null)) => v,
        _ => Value::String(text.to_string()),
    }
}

/// A command-line value of option `o`: by its type (text stays text, `none` is none),
/// else as [`parse_value`] reads it.
pub fn value_of(o: &OptionSpec, text: &str) -> Value {
    match o.value_type() {
        Some(ValueType::Text | ValueType::TextOrList | ValueType::Choice(_)) => Value::String(text.to_string()),
        Some(ValueType::OptionalCount) if text == "none" => Value::Null,
        _ => parse_value(text),
    }
}

/// A value type in words, as errors and docs name it (`a whole number >= 0`).
pub fn type_text(ty: ValueType) -> String {
    match ty {
        ValueType::Count => "a whole number >= 0".into(),
        ValueType::OptionalCount => "a whole number >= 0, or none".into(),
        ValueType::Number => "a number".into(),
        ValueType::Text => "a text".into(),
        ValueType::Choice(words) => format!("one of {}", words.join(", ")),
        ValueType::TextOrList => "a text or a list of texts".into(),
    }
}

/// One requested change: a named option or (`--set`) a dotted path, and its value.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Setting {
    /// Option name ([`options`]) or dotted path.
    pub key: String,
    /// The value (a switch's `true`/`false`).
    pub value: Value,
}

/// The configuration [`merge`] gives.
#[derive(Clone, Debug, PartialEq)]
pub struct Merged {
    /// The learner, its hyper-parameters, evaluation and logging.
    pub train: TrainConfig,
    /// The labeller and its configuration (SEABO's: the kernel's).
    pub labeller: RunLabeller,
    /// The observation leaves of the labeller's key.
    pub key_leaves: KeyLeaves,
}

/// `train` and `seabo` (and the default key leaves) with `settings` applied in order (`algo`
/// first, so that `{algo}` paths follow it), then checked: an unknown option or path, a value
/// of the wrong type, or one out of range is an error that names it.
pub fn merge(train: &TrainConfig, seabo: &SeaboConfig, settings: &[Setting], seabo_rewards: bool) -> Result<Merged> {
    let mut doc = document(train, seabo, &KeyLeaves::default());
    let chooses = |s: &&Setting| option(&s.key).is_some_and(|o| o.name == ALGO || o.name == LABELLER_PATH);
    let mut ordered: Vec<&Setting> = settings.iter().filter(chooses).collect();
    ordered.extend(settings.iter().filter(|s| !chooses(s)));
    for s in ordered {
        let (paths, value, label) = match option(&s.key) {
            Some(o) => {
                let value = match (o.kind, &s.value) {
                    (OptionKind::NegatedSwitch, Value::Bool(b)) => Value::Bool(!b),
                    (_, v) => v.clone(),
                };
                let paths = paths_of(o, &doc, seabo_rewards);
                let algo = doc.get("algo").and_then(Value::as_str).unwrap_or("iql");
                let table = crate::config::Algo::table_of(algo);
                let foreign = paths.iter().find_map(|p| {
                    let head = p.split('.').next().unwrap_or("");
                    (crate::config::Algo::NAMES.contains(&head) && head != table).then_some(head)
                });
                if let Some(other) = foreign {
                    return Err(LearnError::Config(format!(
                        "option `{}` is for algo {other}; this run's algo is {algo}",
                        o.name
                    )));
                }
                if paths.is_empty() {
                    let algo = doc.get("algo").and_then(Value::as_str).unwrap_or("iql").to_string();
                    return Err(LearnError::Config(format!("option `{}` does not apply to algo {algo}", o.name)));
                }
                let labeller = doc.get(LABELLER_PATH).and_then(Value::as_str).unwrap_or("seabo");
                if let Some(other) = owners(o).into_iter().find(|n| RunLabeller::NAMES.contains(n) && n != &labeller) {
                    return Err(LearnError::Config(format!(
                        "option `{}` is {}'s; this run's labeller is {labeller}, whose settings are \
                         --set {labeller}.FIELD=VALUE (docs/labellers.md)",
                        o.name,
                        RunLabeller::about(other).display_name
                    )));
                }
                (paths, value, format!("option `{}`", o.name))
            }
            None => {
                if lookup(&doc, &s.key).is_none() {
                    return Err(LearnError::Config(format!(
                        "unknown option or config path `{}` (options: {}; paths: see `seabo train --help` or a run's run.json)",
                        s.key,
                        options().iter().map(|o| o.name).collect::<Vec<_>>().join(", ")
                    )));
                }
                (vec![s.key.clone()], s.value.clone(), format!("config path `{}`", s.key))
            }
        };
        for p in &paths {
            *lookup_mut(&mut doc, p).expect("paths_of keeps existing paths") = value.clone();
        }
        // Type-check now, so the error names what was set.
        split(doc.clone()).map_err(|e| LearnError::Config(format!("{label} = {value}: {e}")))?;
    }
    let merged = split(doc).map_err(LearnError::Config)?;
    merged.train.validate()?;
    merged.labeller.validate()?;
    Ok(merged)
}

/// The labelling that `settings` ask for (`seabo annotate`, `seabo info`): [`merge`] over the
/// default run, taking only labelling options ([`labelling_options`]) and labeller paths
/// (`otr.epsilon`); a run option is an error that says where it belongs.
pub fn merge_labelling(seabo: &SeaboConfig, settings: &[Setting]) -> Result<(RunLabeller, KeyLeaves)> {
    for s in settings {
        let labelling = match option(&s.key) {
            Some(o) => is_labelling(o),
            None => is_labelling_path(&s.key) && s.key.contains('.'),
        };
        if !labelling {
            return Err(LearnError::Config(format!(
                "`{}` is not a labelling setting: this command takes the labeller's options and \
                 --set LABELLER.FIELD=VALUE (its --help lists them); training options belong to `seabo train`",
                s.key
            )));
        }
    }
    let m = merge(&TrainConfig::default(), seabo, settings, true)?;
    Ok((m.labeller, m.key_leaves))
}

fn split(mut doc: Map<String, Value>) -> std::result::Result<Merged, String> {
    let mut seabo = doc.remove("seabo").unwrap_or(Value::Null);
    let key_leaves = match seabo.as_object_mut().and_then(|m| m.remove(field(KEY_LEAVES_PATH))) {
        Some(v) => key_leaves_from(&v).map_err(|e| format!("{KEY_LEAVES_PATH}: {e}"))?,
        None => KeyLeaves::default(),
    };
    let seabo: SeaboConfig = serde_path_to_error::deserialize(seabo).map_err(|e| format!("seabo.{e}"))?;
    let name = match doc.remove(LABELLER_PATH) {
        Some(Value::String(n)) => n,
        Some(other) => return Err(format!("{LABELLER_PATH}: expected a name, not {other}")),
        None => "seabo".into(),
    };
    if !RunLabeller::NAMES.contains(&name.as_str()) {
        return Err(format!(
            "{LABELLER_PATH}: unknown labeller {name:?}: expected one of {}",
            RunLabeller::NAMES.join(", ")
        ));
    }
    // every labeller's table must be well-typed, the chosen one's is the run's
    let mut labeller = RunLabeller::Kernel(seabo_core::LabellerConfig::Seabo(seabo.clone()));
    for n in RunLabeller::NAMES.into_iter().filter(|n| *n != "seabo") {
        let mut table = doc.remove(n).unwrap_or_else(|| Value::Object(Map::new()));
        if let Value::Object(m) = &mut table {
            m.insert("name".into(), Value::String(n.into()));
        }
        let parsed = RunLabeller::from_value(table, &seabo)?;
        if n == name {
            labeller = parsed;
        }
    }
    let train: TrainConfig = serde_path_to_error::deserialize(Value::Object(doc)).map_err(|e| e.to_string())?;
    Ok(Merged { train, labeller, key_leaves })
}

/// The default of option `o`, as `--help` shows it: read from `TrainConfig::default()` and
/// `SeaboConfig::default()` (an env spec may change the `seabo.*` ones for its datasets).
pub fn default_text(o: &OptionSpec) -> String {
    let show = |v: &Value| match v {
        Value::String(s) => s.clone(),
        Value::Null => "none".into(),
        other => other.to_string(),
    };
    // The default under each algorithm whose table has the option's paths.
    let mut per_algo: Vec<(&str, String)> = Vec::new();
    let mut doc = default_document().clone();
    for algo in crate::config::Algo::NAMES {
        doc.insert("algo".into(), Value::String(algo.into()));
        let paths = paths_of(o, &doc, false);
        let Some(v) = paths.first().and_then(|p| lookup(&doc, p)) else { continue };
        let text = match o.kind {
            OptionKind::NegatedSwitch => format!("{}", !v.as_bool().unwrap_or(true)),
            _ => show(v),
        };
        per_algo.push((algo, text));
    }
    let first = per_algo.first().map(|(_, t)| t.clone()).unwrap_or_default();
    if per_algo.iter().all(|(_, t)| *t == first) || !o.paths.iter().any(|p| p.contains("{algo}")) {
        first
    } else {
        per_algo.iter().map(|(a, t)| format!("{a} {t}")).collect::<Vec<_>>().join(", ")
    }
}

/// `help` of `o` with its default appended, `[default: ...]`.
pub fn help_text(o: &OptionSpec) -> String {
    // Env specs (`envs/*.toml`) give a `SeaboConfig`, not the key leaves.
    let from_env = |p: &&str| p.starts_with("seabo.") && *p != KEY_LEAVES_PATH;
    let env = if o.name != "no_action_dim" && o.paths.iter().any(from_env) {
        "the dataset env's spec (`seabo envs`), else "
    } else {
        ""
    };
    let owner = owner_text(o);
    let owner = if owner.is_empty() { owner } else { format!("{owner}: ") };
    format!("{owner}{} [default: {env}{}]", o.help, default_text(o))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(key: &str, value: Value) -> Setting {
        Setting { key: key.into(), value }
    }

    #[test]
    fn options_and_paths_merge_into_the_config() {
        let Merged { train: t, labeller, key_leaves } = merge(
            &TrainConfig::default(),
            &SeaboConfig::default(),
            &[
                set("expectile", parse_value("0.9")),
                set("lr", parse_value("1e-4")),
                set("eval-every", parse_value("10")),
                set("iql.max_weight", parse_value("50")),
                set("beta", parse_value("1.5")),
                set("no_action_dim", Value::Bool(true)),
                set("mode", parse_value("ss")),
                set("reward_scaling", parse_value("none")),
            ],
            false,
        )
        .unwrap();
        assert_eq!(t.iql.expectile, 0.9);
        assert_eq!((t.iql.actor_lr, t.iql.critic_lr, t.iql.value_lr), (1e-4, 1e-4, 1e-4));
        // `--lr` reaches every optimiser of a learner, TD7's encoder's and SMODICE's discriminator's too
        let td7 = [set("algo", parse_value("td7")), set("lr", parse_value("1e-4"))];
        let m = merge(&TrainConfig::default(), &SeaboConfig::default(), &td7, false).unwrap();
        assert_eq!((m.train.td7.encoder_lr, m.train.td7.critic_lr, m.train.td7.actor_lr), (1e-4, 1e-4, 1e-4));
        let smodice = [set("algo", parse_value("smodice")), set("lr", parse_value("1e-4"))];
        let m = merge(&TrainConfig::default(), &SeaboConfig::default(), &smodice, false).unwrap();
        assert_eq!((m.train.smodice.lr, m.train.smodice.disc_lr), (1e-4, 1e-4), "SMODICE's discriminator's too");
        assert_eq!(t.eval.every, 10);
        assert_eq!(t.iql.max_weight, 50.0);
        assert_eq!(t.reward.dataset_scaling, Some(crate::RewardScaling::None));
        assert_eq!(t.reward.seabo_scaling, None);
        let RunLabeller::Kernel(seabo_core::LabellerConfig::Seabo(s)) = labeller else { panic!("{labeller:?}") };
        assert_eq!(s.beta, 1.5);
        assert!(!s.divide_by_action_dim);
        assert_eq!(s.mode, seabo_core::KeyMode::Ss);
        assert_eq!(key_leaves, KeyLeaves::Auto);
    }

    #[test]
    fn the_labeller_and_its_table_merge_and_the_others_are_still_checked() {
        let m = |settings: &[Setting]| merge(&TrainConfig::default(), &SeaboConfig::default(), settings, true);
        let l = m(&[
            set("labeller", parse_value("otr")),
            set("otr.epsilon", parse_value("0.02")),
            set("otr_use_actions", Value::Bool(true)),
        ])
        .unwrap()
        .labeller;
        let RunLabeller::Kernel(seabo_core::LabellerConfig::Otr(c)) = l else { panic!("{l:?}") };
        assert_eq!((c.epsilon, c.use_actions, c.alpha), (0.02, true, 5.0));
        let l = m(&[set("labeller", parse_value("oril")), set("oril.steps", parse_value("7"))]).unwrap().labeller;
        assert_eq!(l, RunLabeller::Oril(crate::labellers::OrilConfig { steps: 7, ..Default::default() }));
        let e = m(&[set("labeller", parse_value("gail"))]).unwrap_err().to_string();
        assert!(e.contains("unknown labeller \"gail\""), "{e}");
        let e = m(&[set("pwil.subsampling", parse_value("\"many\""))]).unwrap_err().to_string();
        assert!(e.contains("pwil.subsampling"), "{e}");
        let e =
            m(&[set("labeller", parse_value("otr")), set("otr.epsilon", parse_value("0"))]).unwrap_err().to_string();
        assert!(e.contains("otr.epsilon must be"), "{e}");
    }

    #[test]
    fn key_leaves_take_a_string_or_a_list() {
        let m = |k: &str, v: Value| merge(&TrainConfig::default(), &SeaboConfig::default(), &[set(k, v)], true);
        let want = KeyLeaves::Only(vec!["observation".into(), "achieved_goal".into()]);
        assert_eq!(m("key_leaves", parse_value("observation,achieved_goal")).unwrap().key_leaves, want);
        assert_eq!(m("key-leaves", serde_json::json!(["observation", "achieved_goal"])).unwrap().key_leaves, want);
        assert_eq!(m("seabo.key_leaves", parse_value("all")).unwrap().key_leaves, KeyLeaves::All);
        let e = m("key_leaves", parse_value("3")).unwrap_err().to_string();
        assert!(e.contains("option `key_leaves` = 3") && e.contains("a string or a list of leaf paths"), "{e}");
        assert_eq!(help_text(option("key_leaves").unwrap()).rsplit_once("[default: ").unwrap().1, "auto]");
    }

    #[test]
    fn errors_name_the_option_and_the_problem() {
        let m = |k: &str, v: &str| {
            merge(&TrainConfig::default(), &SeaboConfig::default(), &[set(k, parse_value(v))], true)
                .unwrap_err()
                .to_string()
        };
        let e = m("stepz", "3");
        assert!(e.contains("`stepz`") && e.contains("steps"), "{e}");
        let e = m("steps", "many");
        assert!(e.contains("option `steps`") && e.contains("\"many\""), "{e}");
        let e = m("expectile", "1.5");
        assert!(e.contains("expectile must be in (0, 1)"), "{e}");
        let e = m("mode", "sxs");
        assert!(e.contains("option `mode`"), "{e}");
        let e = m("iql.nope", "1");
        assert!(e.contains("`iql.nope`"), "{e}");
    }

    #[test]
    fn help_shows_the_struct_defaults() {
        let h = help_text(option("expectile").unwrap());
        assert!(h.ends_with(&format!("[default: {}]", IqlDefaults::expectile())), "{h}");
        assert!(help_text(option("beta").unwrap()).ends_with("else 0.5]"));
        assert!(help_text(option("no_action_dim").unwrap()).ends_with("[default: false]"));
        let lr = help_text(option("lr").unwrap());
        // Per learner, in the registry's order (a learner added later joins the end).
        assert!(lr.contains("[default: iql 0.0003, td3bc 0.0003, bc 0.0003, rebrac 0.001"), "{lr}");
        let n = help_text(option("normalize_states").unwrap());
        assert!(n.contains("[default: iql false, td3bc true, bc true, rebrac false"), "{n}");
        assert!(help_text(option("lockstep").unwrap()).ends_with("[default: none]"));
    }

    /// The docs cover every registered learner: `--algo`'s help names each one, and
    /// docs/learners.md lists every field of each one's table with its current default.
    #[test]
    fn the_docs_list_every_learners_settings() {
        let algo_help = option("algo").unwrap().help;
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/learners.md");
        let doc = std::fs::read_to_string(path).unwrap();
        let defaults = serde_json::to_value(TrainConfig::default()).unwrap();
        for name in crate::Algo::NAMES {
            assert!(algo_help.contains(name), "--algo's help does not name {name}");
            let table = crate::Algo::table_of(name);
            assert!(doc.contains(&format!("`--algo {name}`")), "docs/learners.md has no section for {name}");
            for (field, value) in defaults[table].as_object().unwrap() {
                let entry = format!("`{table}.{field}` = {value}");
                assert!(doc.contains(&entry), "docs/learners.md does not list {entry} (stale or missing)");
            }
        }
    }

    /// Every word of every choice option is a value its config reads, under a learner that
    /// has the option (so the schema's choices cannot drift from the configs' enums).
    #[test]
    fn every_choice_of_the_schema_merges() {
        for o in options() {
            let Some(ValueType::Choice(words)) = o.value_type() else { continue };
            let algo = owners(o).into_iter().find(|n| crate::Algo::named(n).is_some()).unwrap_or("iql");
            for w in words {
                let word = set(o.name, Value::String((*w).into()));
                let settings = if o.name == ALGO { vec![word] } else { vec![set(ALGO, algo.into()), word] };
                // a GPU backend needs its cargo feature: reading the name is what is checked here
                match merge(&TrainConfig::default(), &SeaboConfig::default(), &settings, true) {
                    Ok(_) => {}
                    Err(e) if o.name == "gradient_backend" && e.to_string().contains("feature") => {}
                    Err(e) => panic!("{} = {w}: {e}", o.name),
                }
            }
        }
    }

    #[test]
    fn owners_come_from_the_tables_an_option_sets() {
        let owners_of = |n: &str| owners(option(n).unwrap());
        assert_eq!(owners_of("expectile"), ["iql"]);
        assert_eq!(owners_of("policy_noise"), ["td3bc", "rebrac", "td7"]);
        assert_eq!(owners_of("alpha"), ["seabo"]);
        assert_eq!(owners_of("otr_use_actions"), ["otr"]);
        assert!(
            owners_of("steps").is_empty() && owners_of("batch_size").is_empty() && owners_of("key_leaves").is_empty()
        );
        assert!(help_text(option("policy_noise").unwrap()).starts_with("TD3+BC, ReBRAC, TD7: std"));
        assert!(help_text(option("beta").unwrap()).starts_with("SEABO: squashing"));
        let labelling: Vec<&str> = labelling_options().map(|o| o.name).collect();
        assert!(labelling.contains(&"labeller") && labelling.contains(&"beta") && labelling.contains(&"key_leaves"));
        assert!(!labelling.contains(&"steps") && !labelling.contains(&"expectile"));
        for name in crate::Algo::NAMES.into_iter().chain(RunLabeller::NAMES) {
            let help = if crate::Algo::named(name).is_some() { "algo" } else { "labeller" };
            assert!(option(help).unwrap().help.contains(name), "--{help}'s help does not name {name}");
        }
    }

    #[test]
    fn another_labellers_option_and_a_training_option_in_annotate_are_errors() {
        let e = merge(
            &TrainConfig::default(),
            &SeaboConfig::default(),
            &[set("beta", parse_value("2")), set("labeller", parse_value("otr"))],
            true,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("option `beta` is SEABO's") && e.contains("--set otr.FIELD=VALUE"), "{e}");
        let e = merge_labelling(&SeaboConfig::default(), &[set("steps", parse_value("5"))]).unwrap_err().to_string();
        assert!(e.contains("`steps` is not a labelling setting"), "{e}");
        let e = merge_labelling(&SeaboConfig::default(), &[set("iql.expectile", parse_value("0.5"))]).unwrap_err();
        assert!(e.to_string().contains("`iql.expectile`"), "{e}");
        let (l, leaves) = merge_labelling(
            &SeaboConfig { beta: 5.0, ..Default::default() },
            &[set("k", parse_value("2")), set("key_leaves", parse_value("all"))],
        )
        .unwrap();
        let RunLabeller::Kernel(seabo_core::LabellerConfig::Seabo(c)) = l else { panic!("{l:?}") };
        assert_eq!((c.k, c.beta, leaves), (2, 5.0, KeyLeaves::All));
        let (l, _) = merge_labelling(
            &SeaboConfig::default(),
            &[set("labeller", parse_value("pwil")), set("pwil.subsampling", parse_value("1"))],
        )
        .unwrap();
        assert_eq!(l.fields()["subsampling"], 1);
    }

    struct IqlDefaults;
    impl IqlDefaults {
        fn expectile() -> f64 {
            crate::IqlConfig::default().expectile
        }
    }
}
