//! What component types a program knows, as a value: each component crate
//! registers its config types with one call (`psearch_explorers::register`),
//! a lab adds its own the same way, and loading an experiment checks every
//! `type` against it.
//!
//! typetag still deserializes the configs; the registry is what can be
//! listed (`psearch list`), tested, and named in an error. Calling a crate's
//! `register` is also what keeps its typetag registrations linked into a
//! binary, so no `use some_crate as _;` is needed.
//!
//! ```
//! # use psearch_core::registry::{Kind, Registry};
//! # use psearch_core::{BuildContext, Explorer, ExplorerConfig, Result};
//! #[derive(Debug, serde::Serialize, serde::Deserialize)]
//! struct MyConfig { beta: f64 }
//! #[typetag::serde(name = "mine")]
//! impl ExplorerConfig for MyConfig {
//!     fn build(&self, _: &BuildContext<'_>) -> Result<Box<dyn Explorer>> { todo!() }
//! }
//! let mut registry = Registry::new();
//! registry.explorer::<MyConfig>("mine", "my exploration", "beta = 1.0");
//! assert!(registry.get(Kind::Explorer, "mine").is_some());
//! assert!(registry.check(Kind::Explorer, "mien").unwrap_err().to_string().contains("`mine`"));
//! ```

use std::fmt;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::config::{ExplorerConfig, PolicyConfig, TaskConfig, UpdaterConfig};
use crate::{Error, Result};

/// The four tables of an experiment, one kind of component each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Kind {
    /// `[policy]`.
    Policy,
    /// `[explorer]`.
    Explorer,
    /// `[updater]`.
    Updater,
    /// `[task]`.
    Task,
}

impl Kind {
    /// Every kind, in the order of an experiment's tables.
    pub const ALL: [Kind; 4] = [Kind::Policy, Kind::Explorer, Kind::Updater, Kind::Task];

    /// The experiment table of this kind (`"policy"`, ...).
    pub fn table(self) -> &'static str {
        match self {
            Kind::Policy => "policy",
            Kind::Explorer => "explorer",
            Kind::Updater => "updater",
            Kind::Task => "task",
        }
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.table())
    }
}

/// One registered component type.
#[derive(Clone)]
pub struct Entry {
    /// Which table it goes in.
    pub kind: Kind,
    /// Its `type` tag (the typetag name).
    pub name: &'static str,
    /// One line on what it is.
    pub doc: &'static str,
    /// The smallest table body that configures it (its required keys), TOML.
    pub example: &'static str,
    /// The example parsed into the config type and written back: every key
    /// with its value, defaults filled in.
    defaults: fn(&str) -> Result<toml::Table>,
}

impl Entry {
    /// Every key of this type's config with its default (required keys take
    /// the example's value), as the config type itself serializes them, so
    /// the list cannot go stale.
    pub fn defaults(&self) -> Result<toml::Table> {
        (self.defaults)(self.example).map_err(|e| {
            Error::Config(format!(
                "{} type `{}`: its registered example does not parse: {e}",
                self.kind, self.name
            ))
        })
    }
}

impl fmt::Debug for Entry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Entry")
            .field("kind", &self.kind)
            .field("name", &self.name)
            .field("doc", &self.doc)
            .finish_non_exhaustive()
    }
}

fn defaults_of<C: DeserializeOwned + Serialize>(example: &str) -> Result<toml::Table> {
    let config: C = toml::from_str(example)?;
    Ok(toml::Table::try_from(&config)?)
}

/// The component types a program knows. Build it with each crate's
/// `register` (the facade's `psearch::registry()` registers all of
/// psearch's own) and add a lab's types with the same calls.
#[derive(Debug, Clone, Default)]
pub struct Registry {
    entries: Vec<Entry>,
}

impl Registry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }

    /// This registry with `register`'s types added: `Registry::new()
    /// .with(psearch_policies::register).with(my_lab::register)`.
    #[must_use]
    pub fn with(mut self, register: fn(&mut Registry)) -> Self {
        register(&mut self);
        self
    }

    fn add(&mut self, entry: Entry) -> &mut Self {
        // A second registration of a name replaces the first: typetag itself
        // refuses a duplicate tag when it deserializes (a test of every
        // shipped config catches that), and one entry per name keeps the
        // list and the errors unambiguous.
        self.entries
            .retain(|e| !(e.kind == entry.kind && e.name == entry.name));
        self.entries.push(entry);
        self
    }

    fn entry<C: DeserializeOwned + Serialize>(
        kind: Kind,
        name: &'static str,
        doc: &'static str,
        example: &'static str,
    ) -> Entry {
        Entry {
            kind,
            name,
            doc,
            example,
            defaults: defaults_of::<C>,
        }
    }

    /// Registers a `[policy]` type; `example` is the smallest TOML body that
    /// configures it (its required keys; `""` when every key has a default).
    pub fn policy<C: PolicyConfig + DeserializeOwned + Serialize>(
        &mut self,
        name: &'static str,
        doc: &'static str,
        example: &'static str,
    ) -> &mut Self {
        self.add(Self::entry::<C>(Kind::Policy, name, doc, example))
    }

    /// Registers an `[explorer]` type (see [`Registry::policy`]).
    pub fn explorer<C: ExplorerConfig + DeserializeOwned + Serialize>(
        &mut self,
        name: &'static str,
        doc: &'static str,
        example: &'static str,
    ) -> &mut Self {
        self.add(Self::entry::<C>(Kind::Explorer, name, doc, example))
    }

    /// Registers an `[updater]` type (see [`Registry::policy`]).
    pub fn updater<C: UpdaterConfig + DeserializeOwned + Serialize>(
        &mut self,
        name: &'static str,
        doc: &'static str,
        example: &'static str,
    ) -> &mut Self {
        self.add(Self::entry::<C>(Kind::Updater, name, doc, example))
    }

    /// Registers a `[task]` type (see [`Registry::policy`]).
    pub fn task<C: TaskConfig + DeserializeOwned + Serialize>(
        &mut self,
        name: &'static str,
        doc: &'static str,
        example: &'static str,
    ) -> &mut Self {
        self.add(Self::entry::<C>(Kind::Task, name, doc, example))
    }

    /// Every registered type, in registration order.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// The types of one kind, in registration order.
    pub fn of_kind(&self, kind: Kind) -> impl Iterator<Item = &Entry> {
        self.entries.iter().filter(move |e| e.kind == kind)
    }

    /// The entry for `name` in `kind`'s table.
    pub fn get(&self, kind: Kind, name: &str) -> Option<&Entry> {
        self.of_kind(kind).find(|e| e.name == name)
    }

    /// `Ok` when `name` is a registered type of `kind`; else an error that
    /// lists the registered ones and names the closest.
    pub fn check(&self, kind: Kind, name: &str) -> Result<()> {
        if self.get(kind, name).is_some() {
            return Ok(());
        }
        let names: Vec<&str> = self.of_kind(kind).map(|e| e.name).collect();
        let closest = names
            .iter()
            .map(|n| (strsim::levenshtein(n, name), *n))
            .min()
            .filter(|(d, n)| *d <= (n.len().max(name.len()) / 2).max(2));
        let mut msg = format!("[{kind}]: unknown type `{name}`");
        if let Some((_, n)) = closest {
            msg.push_str(&format!(" (did you mean `{n}`?)"));
        }
        if names.is_empty() {
            msg.push_str(&format!("; no {kind} type is registered"));
        } else {
            let list: Vec<String> = names.iter().map(|n| format!("`{n}`")).collect();
            msg.push_str(&format!("; registered {kind} types: {}", list.join(", ")));
        }
        msg.push_str(
            " (`psearch list` prints them with their keys; a lab's own type must be registered by its crate's `register`)",
        );
        Err(Error::Config(msg))
    }

    /// What `psearch list` prints: every type of every kind with its one-line
    /// doc and its keys with their defaults.
    pub fn describe(&self) -> Result<String> {
        use std::fmt::Write;
        let mut out = String::new();
        for kind in Kind::ALL {
            let _ = writeln!(out, "[{kind}]");
            for e in self.of_kind(kind) {
                let _ = writeln!(out, "  {:<22} {}", e.name, e.doc);
                for (key, value) in e.defaults()? {
                    let _ = writeln!(out, "      {key} = {}", value_text(&value));
                }
            }
            out.push('\n');
        }
        Ok(out.trim_end().to_string() + "\n")
    }
}

/// A value as it would be written inline in a config.
fn value_text(value: &toml::Value) -> String {
    match value {
        toml::Value::Table(t) => {
            let inner: Vec<String> = t
                .iter()
                .map(|(k, v)| format!("{k} = {}", value_text(v)))
                .collect();
            format!("{{ {} }}", inner.join(", "))
        }
        toml::Value::Array(a) => {
            let inner: Vec<String> = a.iter().map(value_text).collect();
            format!("[{}]", inner.join(", "))
        }
        other => other.to_string(),
    }
}
