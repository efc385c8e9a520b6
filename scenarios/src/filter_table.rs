//! The `[filter]` table: world-derived defaults merged with the file's keys, deserialised into
//! `dmv_agent::FilterConfig` and validated, with errors pointing at the line that set the
//! offending value (see the rule in `scenario.rs`).

use crate::raw::RawScenario;
use crate::scenario::{Area, Ctx, ScenarioError, WorldModel};
use crate::spans::{join, LineCol, SpanIndex};
use dmv_agent::FilterConfig;
use toml::{Table, Value};

/// Where in the world part of the file a filter key's default comes from.
fn world_source(sub: &str) -> Option<String> {
    let (head, tail) = sub.split_once('.').map_or((sub, None), |(h, t)| (h, Some(t)));
    Some(match (head, tail) {
        ("motion", Some("dt")) => "dt".to_owned(),
        ("motion", Some(t)) => format!("odometry.{t}"),
        ("motion", None) => "odometry".to_owned(),
        ("sensor", Some(t)) => format!("sensor.{t}"),
        ("sensor", None) => "sensor".to_owned(),
        ("fov", Some(t)) => format!("fov.{t}"),
        ("fov", None) => "fov".to_owned(),
        ("detection_probability", _) => "sensor.detection_probability".to_owned(),
        ("clutter_intensity", _) => "sensor.clutter_intensity".to_owned(),
        ("delta", _) => "landmarks".to_owned(),
        _ => return None,
    })
}

/// Position for an error about filter key `sub` (e.g. `motion.sigma_speed`): the key in
/// `[filter]` if the file sets it, else the world key its default came from, else `[filter]`.
fn position(ix: &SpanIndex, sub: &str) -> LineCol {
    let own = join("filter", sub);
    if ix.contains(&own) {
        return ix.locate(&own);
    }
    if let Some(w) = world_source(sub).filter(|w| ix.contains(w)) {
        return ix.locate(&w);
    }
    ix.locate(&own)
}

fn deep_merge(base: &mut Table, over: &Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(Value::Table(b)), Value::Table(o)) => deep_merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

fn table(entries: &[(&str, Value)]) -> Value {
    Value::Table(entries.iter().map(|(k, v)| ((*k).to_owned(), v.clone())).collect())
}

/// The effective filter configuration of a scenario.
pub(crate) fn filter_config(
    ctx: &Ctx,
    user: Option<&Table>,
    raw: &RawScenario,
    world: &WorldModel,
    n_landmarks: usize,
    area: &Area,
) -> Result<FilterConfig, ScenarioError> {
    let internal = |e: &dyn std::fmt::Display| ctx.invalid("filter", format!("internal: default filter table: {e}"));
    let mut merged = Table::try_from(FilterConfig::default()).map_err(|e| internal(&e))?;
    let m = &world.motion;
    let s = &world.sensor;
    let f = &world.fov;
    let mut w = vec![
        (
            "motion",
            table(&[("dt", m.dt.into()), ("sigma_speed", m.sigma_speed.into()), ("sigma_turn", m.sigma_turn.into())]),
        ),
        (
            "sensor",
            table(&[
                ("sigma_range", s.sigma_range.into()),
                ("sigma_bearing", s.sigma_bearing.into()),
                ("bearing_offset", s.bearing_offset.into()),
            ]),
        ),
        (
            "fov",
            table(&[
                ("min_range", f.min_range.into()),
                ("max_range", f.max_range.into()),
                ("min_bearing", f.min_bearing.into()),
                ("max_bearing", f.max_bearing.into()),
            ]),
        ),
        ("detection_probability", world.detection_probability.into()),
        ("clutter_intensity", world.clutter_intensity.into()),
    ];
    if n_landmarks > 0 {
        w.push(("delta", (n_landmarks as f64 / area.area()).into()));
    }
    for (k, v) in w {
        merged.insert(k.to_owned(), v);
    }
    if let Some(user) = user {
        deep_merge(&mut merged, user);
    }
    // Deserialise through text so the error span gives the key path of the bad value.
    let text = toml::to_string(&merged).map_err(|e| internal(&e))?;
    let cfg: FilterConfig = match toml::from_str(&text) {
        Ok(c) => c,
        Err(e) => {
            let synth = SpanIndex::parse(&text).map_err(|e| internal(&e.message))?;
            let inner = Ctx { origin: ctx.origin, index: &synth }.serde_error(e.span(), e.message());
            let sub = inner.field().unwrap_or("").to_owned();
            let at = position(ctx.index, &sub);
            return Err(ScenarioError::Field {
                origin: ctx.origin.to_owned(),
                line: at.line,
                column: at.column,
                field: join("filter", &sub),
                message: e.message().trim().to_owned(),
            });
        }
    };
    if cfg.motion.dt != raw.dt {
        return Err(ctx.invalid("filter.motion.dt", format!("must equal dt = {}, got {}", raw.dt, cfg.motion.dt)));
    }
    cfg.validate().map_err(|source| {
        // resolve the wildcard fields of validate() to the sigma that is actually bad
        let sub = match source.field {
            "motion.sigma_*" if cfg.motion.sigma_speed.is_nan() || cfg.motion.sigma_speed < 0.0 => "motion.sigma_speed",
            "motion.sigma_*" => "motion.sigma_turn",
            "sensor.sigma_*" if !(cfg.sensor.sigma_range > 0.0 && cfg.sensor.sigma_range.is_finite()) => {
                "sensor.sigma_range"
            }
            "sensor.sigma_*" => "sensor.sigma_bearing",
            other => other,
        };
        let at = position(ctx.index, sub);
        ScenarioError::Filter {
            origin: ctx.origin.to_owned(),
            line: at.line,
            column: at.column,
            field: join("filter", sub),
            source,
        }
    })?;
    Ok(cfg)
}
