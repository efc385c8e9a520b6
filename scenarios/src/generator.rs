//! Generated teams of N vehicles in the world of `paper-sim` (`team-<N>`, e.g. `team-8`).
//!
//! The layout follows `paper-sim`: the region is a grid of 450 m x 450 m cells (paper-sim is
//! 2 x 2 of them), `cols = ceil(sqrt(N))` wide and `ceil(N / cols)` high, with landmarks at the
//! paper's density (85 per 900 m x 900 m, rounded; seed 6) and the paper's noise, sensor, FoV and
//! T_d = 300 m. Vehicle i drives counter-clockwise rounded-rectangle laps centred in cell i (row
//! major): straight legs and 16-step 90-degree left turns (|Omega| = pi/32 rad/s, turn radius
//! R = v / Omega), loop sides of 250-290 m and speeds of 3.8-4.8 m/s varied by vehicle so the
//! teams are out of phase, starting on side i mod 4 of its loop. A straight leg of a side s is
//! `round((s - 2R) / v)` steps (the quarter turn covers R forward and R sideways), as in
//! paper-sim. Loops keep 80-100 m from their cell's edges, so vehicles in neighbouring cells come
//! within T_d on their inner legs and the adjacency varies over time.
//!
//! The scenario is produced as TOML text and parsed like any file, so it is validated the same
//! way and run logs record the text.

use crate::scenario::{parse, ScenarioError, PAPER_SIM_TOML};

/// Prefix of the generated scenario names.
pub const TEAM_PREFIX: &str = "team-";
/// Largest generated team.
pub const MAX_TEAM: usize = 256;
/// Side of one vehicle's cell \[m\].
pub const CELL_M: f64 = 450.0;
/// Steps of a generated scenario (as paper-sim).
pub const TEAM_STEPS: usize = 720;

/// Grid of a team of `n`: `(columns, rows)`.
#[must_use]
pub fn grid(n: usize) -> (usize, usize) {
    let cols = (1..=n.max(1)).find(|c| c * c >= n).unwrap_or(1);
    (cols, n.max(1).div_ceil(cols))
}

/// One vehicle's loop: start pose `(x, y, theta_deg)`, speed and the control segments of a lap.
#[derive(Clone, Debug, PartialEq)]
pub struct Loop {
    pub start: (f64, f64, f64),
    pub speed: f64,
    /// `(straight steps, side)` of the four legs in driving order.
    pub legs: [usize; 4],
}

/// Quarter-turn steps (16 steps of pi/32).
pub const TURN_STEPS: usize = 16;

/// The loop of vehicle `i` of a team of `n`.
#[must_use]
pub fn vehicle_loop(i: usize, n: usize) -> Loop {
    let (cols, _) = grid(n);
    let (cx, cy) = ((i % cols) as f64 * CELL_M + CELL_M / 2.0, (i / cols) as f64 * CELL_M + CELL_M / 2.0);
    let width = 250.0 + 10.0 * ((i * 3) % 5) as f64;
    let height = 250.0 + 10.0 * ((i * 7 + 2) % 5) as f64;
    let speed = (38 + (i * 7) % 11) as f64 / 10.0;
    let r = speed * TURN_STEPS as f64 * 2.0 / std::f64::consts::PI;
    let leg = |side: f64| ((side - 2.0 * r) / speed).round() as usize;
    let (x0, x1, y0, y1) = (cx - width / 2.0, cx + width / 2.0, cy - height / 2.0, cy + height / 2.0);
    let (w, h) = (leg(width), leg(height));
    let (start, legs) = match i % 4 {
        0 => ((x0 + r, y0, 0.0), [w, h, w, h]),
        1 => ((x1, y0 + r, 90.0), [h, w, h, w]),
        2 => ((x1 - r, y1, 180.0), [w, h, w, h]),
        _ => ((x0, y1 - r, -90.0), [h, w, h, w]),
    };
    Loop { start, speed, legs }
}

/// The TOML text of `team-<n>`.
#[must_use]
pub fn team_toml(n: usize) -> String {
    let (cols, rows) = grid(n);
    let (xm, ym) = (cols as f64 * CELL_M, rows as f64 * CELL_M);
    let landmarks = (85.0 * xm * ym / (900.0 * 900.0)).round() as usize;
    let world: Vec<&str> = PAPER_SIM_TOML
        .lines()
        .filter(|l| ["dt ", "odometry ", "sensor ", "fov "].iter().any(|k| l.starts_with(k)))
        .collect();
    let mut t = format!(
        "# generated: {n} vehicles in the world of paper-sim, {cols} x {rows} cells of {CELL_M} m \
         (dmv_scenarios::generator)\nname = \"{TEAM_PREFIX}{n}\"\nseed = 1\nsteps = {TEAM_STEPS}\n\
         comm_range = 300.0\narea = {{ x = [0.0, {xm:.1}], y = [0.0, {ym:.1}] }}\n\
         landmarks = {{ count = {landmarks}, seed = 6 }}\n{}\n",
        world.join("\n")
    );
    for i in 0..n {
        let l = vehicle_loop(i, n);
        let lap: usize = l.legs.iter().map(|s| s + TURN_STEPS).sum();
        let v = l.speed;
        let segs: Vec<String> = l
            .legs
            .iter()
            .map(|s| format!("{{ steps = {s}, speed = {v:.1} }}, {{ steps = {TURN_STEPS}, speed = {v:.1}, turn = {{ deg = 90 }} }}"))
            .collect();
        t += &format!(
            "\n[[vehicles]]\nid = {i}\ninitial_pose = {{ x = {:.3}, y = {:.3}, theta = {{ deg = {} }} }}\nrepeat = {}\ncontrols = [\n    {},\n]\n",
            l.start.0,
            l.start.1,
            l.start.2,
            TEAM_STEPS.div_ceil(lap),
            segs.join(",\n    ")
        );
    }
    t
}

/// `Some(n)` when `name` is `team-<n>`.
#[must_use]
pub fn team_size_of(name: &str) -> Option<&str> {
    name.strip_prefix(TEAM_PREFIX)
}

/// The generated scenario `team-<n>`; `tail` is the text after `team-`.
pub fn team(tail: &str) -> Result<crate::Scenario, ScenarioError> {
    let origin = format!("generated:{TEAM_PREFIX}{tail}");
    let n =
        tail.parse::<usize>().ok().filter(|n| (1..=MAX_TEAM).contains(n)).ok_or_else(|| ScenarioError::Invalid {
            origin: origin.clone(),
            line: 1,
            column: 1,
            field: "vehicles".into(),
            reason: format!("`{TEAM_PREFIX}{tail}`: the team size must be a number in 1..={MAX_TEAM}"),
        })?;
    parse(&team_toml(n), &origin)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate;

    #[test]
    fn grids_hold_the_team() {
        assert_eq!(grid(1), (1, 1));
        assert_eq!(grid(2), (2, 1));
        assert_eq!(grid(4), (2, 2));
        assert_eq!(grid(5), (3, 2));
        assert_eq!(grid(32), (6, 6));
        for n in 1..=64 {
            let (c, r) = grid(n);
            assert!(c * r >= n && c * (r - 1) < n, "{n}");
        }
    }

    #[test]
    fn leg_lengths_follow_paper_sim() {
        // paper-sim vehicle 0: a 270 m side at 4.2 m/s is 44 steps, a 260 m side 42 steps
        let r = 4.2 * 32.0 / std::f64::consts::PI;
        assert_eq!(((270.0 - 2.0 * r) / 4.2_f64).round(), 44.0);
        assert_eq!(((260.0 - 2.0 * r) / 4.2_f64).round(), 42.0);
        let l = vehicle_loop(0, 4);
        // 250 m x 270 m at 3.8 m/s: R = 38.7 m, legs (250 - 77.4) / 3.8 = 45.4 and 50.7 steps
        assert_eq!((l.speed, l.legs), (3.8, [45, 51, 45, 51]));
    }

    #[test]
    fn generated_teams_stay_in_their_cells_start_apart_and_meet() {
        for n in [2, 5, 8, 32] {
            let s = team(&n.to_string()).unwrap();
            assert_eq!((s.name.clone(), s.vehicles.len(), s.steps), (format!("team-{n}"), n, TEAM_STEPS));
            let (cols, rows) = grid(n);
            assert_eq!((s.area.max_x, s.area.max_y), (cols as f64 * CELL_M, rows as f64 * CELL_M));
            // the paper's landmark density, 85 per 810 000 m^2
            let expected = 85.0 * s.area.area() / 810_000.0;
            assert!((s.landmarks.len() as f64 - expected).abs() <= 0.5, "{n}: {} landmarks", s.landmarks.len());
            for (i, a) in s.vehicles.iter().enumerate() {
                for b in &s.vehicles[i + 1..] {
                    let d = (a.initial_pose.x - b.initial_pose.x).hypot(a.initial_pose.y - b.initial_pose.y);
                    assert!(d > 100.0, "{n}: starts of {} and {} are {d} m apart", a.id, b.id);
                }
            }
            let run = simulate(&s, 0);
            let mut linked = false;
            for st in &run.steps {
                linked |= !st.edges.is_empty();
                for (i, v) in st.vehicles.iter().enumerate() {
                    let p = nalgebra::Vector2::new(v.true_pose.x, v.true_pose.y);
                    assert!(s.area.contains(&p), "{n}: vehicle {i} left the area at step {}: {p:?}", st.t);
                    let (cx, cy) = ((i % cols) as f64 * CELL_M, (i / cols) as f64 * CELL_M);
                    let margin = 50.0;
                    assert!(
                        p.x > cx + margin
                            && p.x < cx + CELL_M - margin
                            && p.y > cy + margin
                            && p.y < cy + CELL_M - margin,
                        "{n}: vehicle {i} left its cell at step {}: {p:?}",
                        st.t
                    );
                }
            }
            assert!(linked, "team-{n}: no two vehicles ever come within T_d");
        }
    }

    #[test]
    fn bad_team_sizes_are_named() {
        for tail in ["0", "x", "257", ""] {
            let e = team(tail).unwrap_err().to_string();
            assert!(e.contains(&format!("team-{tail}")) && e.contains("vehicles"), "{e}");
        }
        assert_eq!(team("3").unwrap(), team("3").unwrap());
    }
}
