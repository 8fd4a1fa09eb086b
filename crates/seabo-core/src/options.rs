//! The option schema: a named option of seabo's commands (`seabo train --beta`,
//! `seabo annotate --otr-use-actions`, `seabo.train(beta=...)`, a sweep file's `beta = ...`)
//! is an [`OptionSpec`], declared once beside the config it sets: SEABO's in
//! [`crate::SeaboConfig::OPTIONS`], another labeller's in its module, a learner's in its
//! registry entry (`seabo-learn`). The command line, the Python keywords, the sweep files'
//! checks and the docs' tables are all made from these declarations; defaults are read from
//! the configs' `Default`, and ranges are checked by their `validate`.

/// The type of an option's value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ValueType {
    /// A whole number >= 0.
    Count,
    /// A whole number >= 0, or none (`none` on the command line).
    OptionalCount,
    /// A number.
    Number,
    /// Free text (a name, a project).
    Text,
    /// One of these words.
    Choice(&'static [&'static str]),
    /// A comma list in one string, or a list of strings.
    TextOrList,
}

impl ValueType {
    /// The type's name, as the schema reports it (`count`, `number`, `choice`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Self::Count => "count",
            Self::OptionalCount => "optional_count",
            Self::Number => "number",
            Self::Text => "text",
            Self::Choice(_) => "choice",
            Self::TextOrList => "text_or_list",
        }
    }

    /// The words a [`ValueType::Choice`] allows (empty for the others).
    pub fn choices(self) -> &'static [&'static str] {
        match self {
            Self::Choice(c) => c,
            _ => &[],
        }
    }
}

/// How an option takes its value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OptionKind {
    /// `--name VALUE`, of this type.
    Value(ValueType),
    /// `--name` alone sets `true` (`--name false` also works).
    Switch,
    /// `--name` alone sets `false` in the config (e.g. `--no-action-dim`).
    NegatedSwitch,
}

/// One named option.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OptionSpec {
    /// Name with `_` (Python keyword, sweep field); the flag is the same with `-`.
    pub name: &'static str,
    /// The dotted config paths it sets (`seabo.beta`, `iql.expectile`); `{algo}` stands for
    /// the run's learner's table.
    pub paths: &'static [&'static str],
    /// What it does, in a sentence or two; the default is appended from the config.
    pub help: &'static str,
    /// How it takes its value.
    pub kind: OptionKind,
}

impl OptionSpec {
    /// `--name VALUE` of type `ty`, setting `paths`.
    pub const fn value(name: &'static str, paths: &'static [&'static str], ty: ValueType, help: &'static str) -> Self {
        Self { name, paths, help, kind: OptionKind::Value(ty) }
    }

    /// `--name` setting `paths` to `true`.
    pub const fn switch(name: &'static str, paths: &'static [&'static str], help: &'static str) -> Self {
        Self { name, paths, help, kind: OptionKind::Switch }
    }

    /// `--name` setting `paths` to `false`.
    pub const fn negated(name: &'static str, paths: &'static [&'static str], help: &'static str) -> Self {
        Self { name, paths, help, kind: OptionKind::NegatedSwitch }
    }

    /// The type of the value the user gives (a switch's is a boolean: `None`).
    pub fn value_type(&self) -> Option<ValueType> {
        match self.kind {
            OptionKind::Value(t) => Some(t),
            _ => None,
        }
    }
}
