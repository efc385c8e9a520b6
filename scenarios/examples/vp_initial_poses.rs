//! Initial poses of the Victoria Park virtual vehicles from a single-vehicle run (Section VII-C:
//! "set by combining the result of running an SV-SLAM and the available intermittent GPS").
//!
//! Runs one `dmv_agent::slam::Vehicle` with the `victoria-park` scenario's filter over the whole
//! input stream from the first input, starting at the first GPS fix with the heading given on
//! the command line (default 0.053 rad: the heading whose dead reckoning best fits the first
//! 20 s of GPS), and prints its pose estimate at the start of each virtual vehicle's window next
//! to the GPS fix there, and the `initial_poses` line for the scenario file (GPS position, SV-SLAM
//! heading).
//!
//! `cargo run --release -p dmv-scenarios --example vp_initial_poses [-- HEADING]`

use dmv_agent::slam::{vehicle_seed, Vehicle};
use dmv_scenarios::datasets::load_victoria_park;
use dmv_scenarios::datasets::victoria_team::{victoria_team, VictoriaSpec};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let heading: f64 = std::env::args().nth(1).map_or(Ok(0.053), |a| a.parse())?;
    let s = dmv_scenarios::load("victoria-park")?;
    let d = s.dataset.as_ref().ok_or("victoria-park has no dataset")?;
    let vp = load_victoria_park(&d.dir)?;
    let cut = vp.paper_cut()?;
    let whole = VictoriaSpec {
        vehicles: 1,
        inputs_per_vehicle: vp.inputs.len() - 1,
        exchange_every: 1,
        comm_range: 0.0,
        initial_headings: Some(vec![heading]),
        fov: s.filter.fov,
        steps: None,
    };
    let team = victoria_team(&vp, &whole)?;
    let start = team.run.initial_poses[0];
    let mut v = Vehicle::new(0, s.filter.clone(), start, vehicle_seed(s.seed, 0, 0));
    let mut at_start = vec![None; cut.len()];
    let (mut err, mut n) = (0.0, 0usize);
    for (k, st) in team.run.steps.iter().enumerate() {
        for (w, window) in cut.iter().enumerate() {
            if window.start_index == k {
                at_start[w] = Some(v.pose_estimate());
            }
        }
        let vs = &st.vehicles[0];
        let r = v.step(&vs.odometry, &vs.measurements);
        if vs.has_truth {
            err += r.pose.distance(&vs.true_pose);
            n += 1;
        }
    }
    println!(
        "single-vehicle run over {} steps: mean error against GPS {:.2} m ({n} fixes)",
        team.run.steps.len(),
        err / n.max(1) as f64
    );
    let mut poses = Vec::new();
    for (w, window) in cut.iter().enumerate() {
        let p = at_start[w].ok_or("window start not reached")?;
        let g = window.start_gps;
        println!(
            "vehicle {w}: input {} t = {:.1} s  SV-SLAM ({:.2}, {:.2}, {:.3})  GPS ({:.2}, {:.2})  distance {:.2} m",
            window.start_index,
            window.t_start,
            p.x,
            p.y,
            p.theta,
            g.x,
            g.y,
            (p.x - g.x).hypot(p.y - g.y)
        );
        poses.push(format!("[{:.3}, {:.3}, {:.4}]", g.x, g.y, p.theta));
    }
    println!("initial_poses = [{}]", poses.join(", "));
    Ok(())
}
