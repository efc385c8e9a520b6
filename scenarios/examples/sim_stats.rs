//! Prints the design figures of a scenario: `sim_stats [scenario] [trial]`, and with
//! `--landmark-seeds N` the in-view mean and coverage for landmark seeds 1..=N (used to
//! choose the paper-sim landmark seed; the trajectories stay fixed).

use dmv_scenarios::{load, simulate, stats};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().map_or("paper-sim", String::as_str);
    let scenario = match load(name) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    if let Some(pos) = args.iter().position(|a| a == "--landmark-seeds") {
        let n: u64 = args.get(pos + 1).and_then(|s| s.parse().ok()).unwrap_or(40);
        let count = scenario.landmarks.len();
        for seed in 1..=n {
            let text = scenario.source.replacen(
                &format!("landmarks = {{ count = {count}, seed = "),
                &format!("landmarks = {{ count = {count}, seed = {seed} }} # "),
                1,
            );
            match dmv_scenarios::parse(&text, "seed-sweep") {
                Ok(s) => {
                    let st = stats(&simulate(&s, 0));
                    println!("landmark seed {seed:3}: in view {:.3}, coverage {:.3}", st.in_view_mean, st.coverage);
                }
                Err(e) => {
                    eprintln!("{e}");
                    std::process::exit(2);
                }
            }
        }
        return;
    }
    let trial: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let run = simulate(&scenario, trial);
    println!("{} ({}), trial {trial}", scenario.name, scenario.origin);
    println!("{}", stats(&run));
}
