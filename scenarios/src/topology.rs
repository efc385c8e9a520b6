//! Topology scripts: scripted adjacency on top of (or instead of) the distance rule, shared by
//! in-process and multi-process runs.
//!
//! # Format
//! ```toml
//! vehicles = 4                      # ids are 0..vehicles
//!
//! [partitions]                      # named groups of vehicles (a vehicle in at most one)
//! west = [0, 1]
//! east = [2, 3]
//!
//! [[window]]                        # active for from <= t <= to (both inclusive)
//! from = 100
//! to = 200
//! mode = "replace"                  # "replace" (default) | "add" | "remove"
//! edges = [[0, 1], [1, 2]]          # optional; without it the window applies no edge set
//! partition = ["west", "east"]      # optional: no links across these groups
//!
//! [[event]]                         # from step `at` on, the link's state is forced
//! at = 150
//! up = [[0, 3]]                     # forced up
//! down = [[1, 2]]                   # forced down
//! clear = [[2, 3]]                  # back to the rule (windows/distance)
//!
//! [drop]                            # random per-link, per-step loss
//! probability = 0.1
//! seed = 7
//! from = 0                          # optional, inclusive
//! to = 1000                         # optional, inclusive
//! ```
//!
//! # Evaluation at step `t` ([`Topology::edges`])
//! 1. Start from the distance-rule edges the caller passes in.
//! 2. Every window with `from <= t <= to`, in file order: with `edges`, `replace` sets the
//!    link set to them, `add` unites, `remove` subtracts; then, with `partition`, every link
//!    between vehicles of different groups is cut. Vehicles in none of the listed groups form
//!    one more group of their own (they keep links among themselves only).
//! 3. Events with `at <= t`, in order of `at` (file order on ties): each listed link is forced
//!    up or down, or released (`clear`); the last word per link wins. Forced states override
//!    the windows, including partitions.
//! 4. Drop: each remaining link (a, b) is lost at step t with `probability`, decided by a
//!    ChaCha8 RNG seeded from (seed, t, a, b) alone, so the result never depends on the order
//!    or number of calls.
//!
//! The result is sorted, with a < b, deduplicated, and limited to ids < `n_vehicles`.

use crate::spans::{LineCol, SpanIndex};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};

/// How a window's `edges` combine with the links so far.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The window's edges are the link set.
    #[default]
    Replace,
    /// The window's edges are added.
    Add,
    /// The window's edges are removed.
    Remove,
}

/// A time window of scripted adjacency.
#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    pub from: usize,
    pub to: usize,
    pub mode: Mode,
    pub edges: Option<Vec<(usize, usize)>>,
    /// The groups named in `partition`, resolved to vehicle ids.
    pub partition: Vec<Vec<usize>>,
}

/// Link state changes from step `at` on.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkEvent {
    pub at: usize,
    pub up: Vec<(usize, usize)>,
    pub down: Vec<(usize, usize)>,
    pub clear: Vec<(usize, usize)>,
}

/// Random per-link, per-step loss.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkDrop {
    pub probability: f64,
    pub seed: u64,
    pub from: usize,
    pub to: usize,
}

/// A parsed, validated topology script.
#[derive(Clone, Debug, PartialEq)]
pub struct Topology {
    /// The file path (or the origin given to [`Topology::parse`]).
    pub origin: String,
    /// The full text, for run logs and for shipping to other processes.
    pub source: String,
    pub vehicles: usize,
    /// Named groups, sorted by name.
    pub partitions: Vec<(String, Vec<usize>)>,
    pub windows: Vec<Window>,
    /// Sorted by `at`, file order on ties.
    pub events: Vec<LinkEvent>,
    pub drop: Option<LinkDrop>,
}

/// Why a topology script could not be used. All but `Io` name origin, line and field.
#[derive(Debug, thiserror::Error)]
pub enum TopologyError {
    /// The file could not be read.
    #[error("{path}: cannot read topology file: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML.
    #[error("{origin}:{line}:{column}: TOML syntax error{}: {message}", near.as_ref().map(|k| format!(" near `{k}`")).unwrap_or_default())]
    Syntax { origin: String, line: usize, column: usize, near: Option<String>, message: String },
    /// A key of the wrong type, an unknown key or a missing one.
    #[error("{origin}:{line}:{column}: field `{field}`: {message}")]
    Field { origin: String, line: usize, column: usize, field: String, message: String },
    /// A value that parses but is out of range or inconsistent (ids, names, windows).
    #[error("{origin}:{line}:{column}: field `{field}`: {reason}")]
    Invalid { origin: String, line: usize, column: usize, field: String, reason: String },
}

impl TopologyError {
    /// The 1-based line the error points at, when it has one.
    #[must_use]
    pub fn line(&self) -> Option<usize> {
        match self {
            Self::Io { .. } => None,
            Self::Syntax { line, .. } | Self::Field { line, .. } | Self::Invalid { line, .. } => Some(*line),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTopology {
    vehicles: usize,
    #[serde(default)]
    partitions: BTreeMap<String, Vec<usize>>,
    #[serde(default)]
    window: Vec<RawWindow>,
    #[serde(default)]
    event: Vec<RawEvent>,
    drop: Option<RawDrop>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWindow {
    from: usize,
    to: usize,
    #[serde(default)]
    mode: Mode,
    edges: Option<Vec<[usize; 2]>>,
    #[serde(default)]
    partition: Vec<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEvent {
    at: usize,
    #[serde(default)]
    up: Vec<[usize; 2]>,
    #[serde(default)]
    down: Vec<[usize; 2]>,
    #[serde(default)]
    clear: Vec<[usize; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDrop {
    probability: f64,
    seed: u64,
    from: Option<usize>,
    to: Option<usize>,
}

struct Ctx<'a> {
    origin: &'a str,
    index: &'a SpanIndex,
    vehicles: usize,
}

impl Ctx<'_> {
    fn invalid(&self, field: &str, reason: impl Into<String>) -> TopologyError {
        let LineCol { line, column } = self.index.locate(field);
        TopologyError::Invalid {
            origin: self.origin.to_owned(),
            line,
            column,
            field: field.to_owned(),
            reason: reason.into(),
        }
    }

    fn id(&self, field: &str, id: usize) -> Result<usize, TopologyError> {
        if id < self.vehicles {
            Ok(id)
        } else {
            Err(self
                .invalid(field, format!("vehicle id {id} out of range: the script has vehicles = {}", self.vehicles)))
        }
    }

    /// Validates a list of links `[a, b]`, returning them as (min, max).
    fn links(&self, field: &str, raw: &[[usize; 2]]) -> Result<Vec<(usize, usize)>, TopologyError> {
        raw.iter()
            .enumerate()
            .map(|(k, &[a, b])| {
                let f = format!("{field}[{k}]");
                let (a, b) = (self.id(&f, a)?, self.id(&f, b)?);
                if a == b {
                    return Err(self.invalid(&f, format!("a link needs two different vehicles, got [{a}, {b}]")));
                }
                Ok((a.min(b), a.max(b)))
            })
            .collect()
    }
}

impl Topology {
    /// Reads and parses a topology file.
    pub fn load(path: &str) -> Result<Self, TopologyError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| TopologyError::Io { path: path.to_owned(), source })?;
        Self::parse(&text, path)
    }

    /// Parses and validates a topology script; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, TopologyError> {
        let index = SpanIndex::parse(text).map_err(|e| TopologyError::Syntax {
            origin: origin.to_owned(),
            line: e.at.line,
            column: e.at.column,
            near: e.near,
            message: e.message,
        })?;
        let raw: RawTopology = toml::from_str(text).map_err(|e| {
            let (at, field) = index.serde_location(e.span(), e.message());
            TopologyError::Field {
                origin: origin.to_owned(),
                line: at.line,
                column: at.column,
                field,
                message: e.message().trim().to_owned(),
            }
        })?;
        let ctx = Ctx { origin, index: &index, vehicles: raw.vehicles };
        if raw.vehicles == 0 {
            return Err(ctx.invalid("vehicles", "must be at least 1"));
        }
        let mut owner: BTreeMap<usize, &str> = BTreeMap::new();
        let mut partitions = Vec::new();
        for (name, ids) in &raw.partitions {
            let field = format!("partitions.{name}");
            if ids.is_empty() {
                return Err(ctx.invalid(&field, "a partition group needs at least one vehicle"));
            }
            for (k, &id) in ids.iter().enumerate() {
                ctx.id(&format!("{field}[{k}]"), id)?;
                if let Some(other) = owner.insert(id, name) {
                    if other != name {
                        return Err(ctx.invalid(&field, format!("vehicle {id} is already in group `{other}`")));
                    }
                }
            }
            partitions.push((name.clone(), ids.clone()));
        }
        let mut windows = Vec::with_capacity(raw.window.len());
        for (i, w) in raw.window.iter().enumerate() {
            let field = format!("window[{i}]");
            if w.from > w.to {
                return Err(ctx.invalid(&format!("{field}.from"), format!("from = {} is after to = {}", w.from, w.to)));
            }
            let edges = w.edges.as_ref().map(|e| ctx.links(&format!("{field}.edges"), e)).transpose()?;
            let mut groups = Vec::with_capacity(w.partition.len());
            for (k, name) in w.partition.iter().enumerate() {
                let group = raw.partitions.get(name).ok_or_else(|| {
                    let known: Vec<&str> = raw.partitions.keys().map(String::as_str).collect();
                    ctx.invalid(
                        &format!("{field}.partition[{k}]"),
                        format!(
                            "unknown partition `{name}` (defined: {})",
                            if known.is_empty() { "none".to_owned() } else { known.join(", ") }
                        ),
                    )
                })?;
                groups.push(group.clone());
            }
            windows.push(Window { from: w.from, to: w.to, mode: w.mode, edges, partition: groups });
        }
        let mut events = Vec::with_capacity(raw.event.len());
        for (i, e) in raw.event.iter().enumerate() {
            let field = format!("event[{i}]");
            let up = ctx.links(&format!("{field}.up"), &e.up)?;
            let down = ctx.links(&format!("{field}.down"), &e.down)?;
            let clear = ctx.links(&format!("{field}.clear"), &e.clear)?;
            if let Some(l) = up
                .iter()
                .find(|l| down.contains(l) || clear.contains(l))
                .or_else(|| down.iter().find(|l| clear.contains(l)))
            {
                return Err(ctx.invalid(&field, format!("link [{}, {}] is given two states in one event", l.0, l.1)));
            }
            events.push(LinkEvent { at: e.at, up, down, clear });
        }
        events.sort_by_key(|e| e.at); // stable: file order on ties
        let drop = match &raw.drop {
            None => None,
            Some(d) => {
                if !(0.0..=1.0).contains(&d.probability) {
                    return Err(ctx.invalid("drop.probability", format!("must be in [0, 1], got {}", d.probability)));
                }
                let (from, to) = (d.from.unwrap_or(0), d.to.unwrap_or(usize::MAX));
                if from > to {
                    return Err(ctx.invalid("drop.from", format!("from = {from} is after to = {to}")));
                }
                Some(LinkDrop { probability: d.probability, seed: d.seed, from, to })
            }
        };
        Ok(Self {
            origin: origin.to_owned(),
            source: text.to_owned(),
            vehicles: raw.vehicles,
            partitions,
            windows,
            events,
            drop,
        })
    }

    /// Checks the script against a scenario's vehicle count.
    pub fn check_vehicles(&self, n_vehicles: usize) -> Result<(), TopologyError> {
        if n_vehicles == self.vehicles {
            return Ok(());
        }
        let index = SpanIndex::parse(&self.source).map_err(|e| TopologyError::Syntax {
            origin: self.origin.clone(),
            line: e.at.line,
            column: e.at.column,
            near: e.near,
            message: e.message,
        })?;
        let ctx = Ctx { origin: &self.origin, index: &index, vehicles: self.vehicles };
        Err(ctx
            .invalid("vehicles", format!("the script is for {} vehicles but the run has {n_vehicles}", self.vehicles)))
    }

    /// The links at step `t` (see the module doc for the order of the rules).
    #[must_use]
    pub fn edges(&self, t: usize, distance_edges: &[(usize, usize)], n_vehicles: usize) -> Vec<(usize, usize)> {
        let norm = |&(a, b): &(usize, usize)| (a.min(b), a.max(b));
        let mut set: BTreeSet<(usize, usize)> = distance_edges.iter().map(norm).collect();
        for w in self.windows.iter().filter(|w| w.from <= t && t <= w.to) {
            if let Some(edges) = &w.edges {
                match w.mode {
                    Mode::Replace => set = edges.iter().copied().collect(),
                    Mode::Add => set.extend(edges.iter().copied()),
                    Mode::Remove => edges.iter().for_each(|e| {
                        set.remove(e);
                    }),
                }
            }
            if !w.partition.is_empty() {
                let group = |v: usize| w.partition.iter().position(|g| g.contains(&v));
                set.retain(|&(a, b)| group(a) == group(b));
            }
        }
        let mut forced: BTreeMap<(usize, usize), bool> = BTreeMap::new();
        for e in self.events.iter().take_while(|e| e.at <= t) {
            e.up.iter().for_each(|l| {
                forced.insert(*l, true);
            });
            e.down.iter().for_each(|l| {
                forced.insert(*l, false);
            });
            e.clear.iter().for_each(|l| {
                forced.remove(l);
            });
        }
        for (l, up) in forced {
            if up {
                set.insert(l);
            } else {
                set.remove(&l);
            }
        }
        set.into_iter()
            .filter(|&(a, b)| a != b && b < n_vehicles)
            .filter(|&(a, b)| self.drop.is_none_or(|d| !d.drops(t, a, b)))
            .collect()
    }
}

impl LinkDrop {
    /// Whether link (a, b), a < b, is lost at step t: one uniform draw from a ChaCha8 RNG
    /// seeded with `splitmix64(splitmix64(splitmix64(seed) ^ t) ^ (a << 32 | b))`.
    #[must_use]
    pub fn drops(&self, t: usize, a: usize, b: usize) -> bool {
        use crate::sim::splitmix64;
        if t < self.from || t > self.to || self.probability <= 0.0 {
            return false;
        }
        let pair = ((a as u64) << 32) ^ (b as u64);
        let key = splitmix64(splitmix64(splitmix64(self.seed) ^ t as u64) ^ pair);
        let mut rng = ChaCha8Rng::seed_from_u64(key);
        crate::scenario::unit_f64(&mut rng) < self.probability
    }
}
