//! The registry that names the tasks, and how a task's configuration is resolved from its
//! defaults, a JSON file and `key=value` settings.

use super::{Experiment, ExperimentError, Instance, Result};
use direx_core::validate::{Check, Valid};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::marker::PhantomData;

/// A task as the registry sees it: a name, a one-line summary, a JSON configuration with
/// defaults, and a way to build the [`Experiment`] from it.
pub trait TaskEntry: Send + Sync {
    /// The name `direx run <name>` takes.
    fn name(&self) -> &'static str;

    /// One line for `direx tasks`.
    fn summary(&self) -> &'static str;

    /// The default configuration, a JSON object whose keys are the valid settings.
    fn default_config(&self) -> serde_json::Value;

    /// One line per configuration key, `(key, description)`; `direx describe` prints them
    /// beside the defaults. Empty by default.
    fn keys(&self) -> &'static [(&'static str, &'static str)] {
        &[]
    }

    /// `config` read as the task's configuration and written back (defaults filled in),
    /// or what is wrong with it.
    fn normalise(
        &self,
        config: &serde_json::Value,
    ) -> std::result::Result<serde_json::Value, serde_json::Error>;

    /// The task built from a configuration (validated first).
    fn build(&self, config: serde_json::Value) -> Result<Instance>;
}

/// A task with a serde configuration: implement this (and [`Experiment`]) on the task type
/// and register it with [`Registry::with`].
pub trait TaskDef: Experiment + Sized + 'static {
    /// The registry name.
    const NAME: &'static str;
    /// One line for `direx tasks`.
    const SUMMARY: &'static str;
    /// One line per configuration key, `(key, description)`, for `direx describe`.
    const KEYS: &'static [(&'static str, &'static str)] = &[];
    /// The configuration: serde with defaults for absent keys and unknown keys rejected
    /// (`#[serde(default, deny_unknown_fields)]`), validated by [`Check`].
    type Config: Serialize + DeserializeOwned + Default + Check;

    /// The task for a validated configuration.
    fn from_config(config: Valid<Self::Config>) -> direx_core::Result<Self>;
}

/// The registry entry of a [`TaskDef`].
pub struct Entry<T>(PhantomData<fn() -> T>);

impl<T> Default for Entry<T> {
    fn default() -> Self {
        Entry(PhantomData)
    }
}

impl<T: TaskDef> TaskEntry for Entry<T>
where
    <T::Config as Check>::Error: std::error::Error + Send + Sync + 'static,
{
    fn name(&self) -> &'static str {
        T::NAME
    }

    fn summary(&self) -> &'static str {
        T::SUMMARY
    }

    fn default_config(&self) -> serde_json::Value {
        serde_json::to_value(T::Config::default()).unwrap_or(serde_json::Value::Null)
    }
    fn keys(&self) -> &'static [(&'static str, &'static str)] {
        T::KEYS
    }

    fn normalise(
        &self,
        config: &serde_json::Value,
    ) -> std::result::Result<serde_json::Value, serde_json::Error> {
        let parsed: T::Config = serde_json::from_value(config.clone())?;
        serde_json::to_value(parsed)
    }

    fn build(&self, config: serde_json::Value) -> Result<Instance> {
        let parsed: T::Config =
            serde_json::from_value(config).map_err(|e| ExperimentError::BadConfig {
                task: T::NAME,
                source: Box::new(e),
            })?;
        let valid = parsed.check().map_err(|e| ExperimentError::BadConfig {
            task: T::NAME,
            source: Box::new(e),
        })?;
        Ok(Instance::build::<T>(valid)?)
    }
}

/// The tasks `direx` knows, by name.
#[derive(Default)]
pub struct Registry {
    entries: Vec<Box<dyn TaskEntry>>,
}

impl Registry {
    /// This registry with task `T` added.
    #[must_use]
    pub fn with<T: TaskDef>(mut self) -> Self
    where
        <T::Config as Check>::Error: std::error::Error + Send + Sync + 'static,
    {
        self.register(Box::new(Entry::<T>::default()));
        self
    }

    /// Adds `entry`, replacing a task of the same name.
    pub fn register(&mut self, entry: Box<dyn TaskEntry>) {
        self.entries.retain(|e| e.name() != entry.name());
        self.entries.push(entry);
    }

    /// The task called `name`.
    pub fn get(&self, name: &str) -> Result<&dyn TaskEntry> {
        self.entries
            .iter()
            .find(|e| e.name() == name)
            .map(|e| e.as_ref())
            .ok_or_else(|| ExperimentError::UnknownTask {
                name: name.to_owned(),
                known: self.names().join(", "),
            })
    }

    /// Every task's name, in registration order.
    pub fn names(&self) -> Vec<&'static str> {
        self.entries.iter().map(|e| e.name()).collect()
    }

    /// Every task, in registration order.
    pub fn entries(&self) -> impl Iterator<Item = &dyn TaskEntry> {
        self.entries.iter().map(|e| e.as_ref())
    }
}

/// A task's configuration: its defaults, then the keys of `file` (a JSON object), then each
/// `key=value` of `sets` in order. A value is read as JSON when it parses (numbers, `true`,
/// `[0.5, 0.5]`, `null`) and as a string otherwise (`ilc_map=refit`). An unknown key, or a
/// value its key cannot take, is an error naming the key and the valid keys.
pub fn resolve_config(
    entry: &dyn TaskEntry,
    file: Option<serde_json::Value>,
    sets: &[String],
) -> Result<serde_json::Value> {
    let task = entry.name();
    let mut config = entry.default_config();
    let Some(object) = config.as_object_mut() else {
        return Err(ExperimentError::NotObject {
            task,
            what: "the task's default configuration",
        });
    };
    let keys: Vec<String> = object.keys().cloned().collect();
    let valid = keys.join(", ");
    let unknown = |key: &str| ExperimentError::UnknownKey {
        task,
        key: key.to_owned(),
        valid: valid.clone(),
    };
    let mut given: Vec<(String, serde_json::Value)> = Vec::new();
    if let Some(file) = file {
        let serde_json::Value::Object(map) = file else {
            return Err(ExperimentError::NotObject {
                task,
                what: "--config: the file",
            });
        };
        given.extend(map);
    }
    for set in sets {
        let Some((key, value)) = set.split_once('=') else {
            return Err(ExperimentError::SetSyntax {
                task,
                given: set.clone(),
                valid: valid.clone(),
            });
        };
        let key = key.trim();
        let value = serde_json::from_str(value.trim())
            .unwrap_or_else(|_| serde_json::Value::String(value.trim().to_owned()));
        given.push((key.to_owned(), value));
    }
    for (key, value) in given {
        if !keys.contains(&key) {
            return Err(unknown(&key));
        }
        object.insert(key.clone(), value);
        entry
            .normalise(&serde_json::Value::Object(object.clone()))
            .map_err(|source| ExperimentError::BadValue {
                task,
                key,
                source,
                valid: valid.clone(),
            })?;
    }
    entry
        .normalise(&config)
        .map_err(|e| ExperimentError::BadConfig {
            task,
            source: Box::new(e),
        })
}

/// One configuration key as [`describe`] lists it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KeyDescription {
    /// The key, as `--set key=value` takes it.
    pub key: String,
    /// Its value in the configuration described.
    pub value: serde_json::Value,
    /// Its default.
    pub default: serde_json::Value,
    /// One line on what it sets (empty when the task gives none).
    pub description: String,
}

/// What `direx describe` prints about a task: θ₁, what θ's entries are, the cost parts,
/// the signals a robot tell needs, and every configuration key with its value, default
/// and description.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Description {
    /// The registry name.
    pub task: &'static str,
    /// The one-line summary.
    pub summary: &'static str,
    /// θ's length (`null` when the configuration does not build, e.g. `external` without
    /// a DMP).
    pub theta_length: Option<usize>,
    /// θ₁, the initial policy.
    pub theta_1: Option<Vec<f64>>,
    /// θ's entries, block by block in order.
    pub theta_layout: Vec<super::ThetaBlock>,
    /// The named parts of the cost, in the order `eval` prints them.
    pub cost_parts: Vec<&'static str>,
    /// The signals a told outcome carries (a robot session's `tell --signal`).
    pub signals: Vec<super::SignalNeed>,
    /// Whether the user's robot executes the trials (one cost per plan sample then).
    pub on_robot: Option<bool>,
    /// The learners `direx run` runs by default.
    pub default_learners: Vec<String>,
    /// Why the configuration does not build, when it does not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_built: Option<String>,
    /// Every configuration key.
    pub keys: Vec<KeyDescription>,
}

/// Describes task `entry` in configuration `config` (resolved, e.g. by
/// [`resolve_config`]); a configuration that does not build still lists its keys.
pub fn describe(entry: &dyn TaskEntry, config: serde_json::Value) -> Description {
    let defaults = entry.default_config();
    let docs = entry.keys();
    let keys = match (&config, &defaults) {
        (serde_json::Value::Object(values), serde_json::Value::Object(defaults)) => values
            .iter()
            .map(|(key, value)| KeyDescription {
                key: key.clone(),
                value: value.clone(),
                default: defaults
                    .get(key)
                    .cloned()
                    .unwrap_or(serde_json::Value::Null),
                description: docs
                    .iter()
                    .find(|(k, _)| k == key)
                    .map_or(String::new(), |(_, d)| (*d).to_owned()),
            })
            .collect(),
        _ => Vec::new(),
    };
    let mut description = Description {
        task: entry.name(),
        summary: entry.summary(),
        theta_length: None,
        theta_1: None,
        theta_layout: Vec::new(),
        cost_parts: Vec::new(),
        signals: Vec::new(),
        on_robot: None,
        default_learners: Vec::new(),
        not_built: None,
        keys,
    };
    match entry.build(config) {
        Ok(instance) => {
            let theta_1 = instance.setup().theta_1.clone();
            let mut layout = instance.layout();
            if layout.is_empty() {
                layout.push(super::ThetaBlock::new(
                    "theta",
                    theta_1.len(),
                    "the task's parameters",
                    "",
                ));
            }
            description.theta_length = Some(theta_1.len());
            description.theta_1 = Some(theta_1.iter().copied().collect());
            description.theta_layout = layout;
            description.cost_parts = instance.cost_parts().to_vec();
            description.signals = instance.signals();
            description.on_robot = Some(instance.on_robot());
            description.default_learners = instance
                .default_learners()
                .iter()
                .map(|k| k.name().to_owned())
                .collect();
        }
        Err(e) => description.not_built = Some(e.to_string()),
    }
    description
}
