//! `dmvslam table1` and `dmvslam table2`: the paper's Table I (Section VII-A, paper-sim; with
//! `--known-association --no-clutter` the setting of Fig. 5(b)) and Table II (Section VII-B,
//! MRCLAM), every row one (algorithm, L) of the registry ([`crate::algorithms`]) run over the
//! same trials' inputs, our figures beside the paper's. Rows and trials run in parallel (rayon);
//! every trial's inputs are computed once and shared by all rows, and every result is a pure
//! function of (scenario, seed, trial), whatever the scheduling (the timings aside).

use crate::algorithms::{run_algorithm_trial, Algorithm, AlgorithmError, ScoredTrial};
use crate::inprocess::{ospa_params, summarise_scores};
use crate::report::{paper_column, OspaParams, PaperColumn, Summary, TrialSummary};
use dmv_scenarios::{trial_inputs, Scenario, SimRun};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The schema tag of `table1 --json`.
pub const TABLE1_SCHEMA: &str = "dmvslam.table1.v1";
/// The schema tag of `table2 --json`.
pub const TABLE2_SCHEMA: &str = "dmvslam.table2.v1";

/// Which table, and in which setting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TableKind {
    /// Table I: unknown association, the scenario's clutter.
    Table1,
    /// Fig. 5(b): known association (the KA baselines), clutter off in the simulated world.
    Table1KnownAssociation,
    /// Table II: MRCLAM, DMV-PHD-SLAM and D-FastSLAM-KA.
    Table2,
}

impl TableKind {
    /// The rows: (algorithm, L), in the order of the paper's columns (a centralised algorithm once).
    #[must_use]
    pub fn rows(self) -> Vec<(Algorithm, usize)> {
        self.rows_with(false)
    }

    /// [`rows`](Self::rows), with DMV-PHD-SLAM-V1 at L = 0, 1, 2 after DMV-PHD-SLAM in Table I
    /// when `with_v1` (opt-in: V1 takes minutes per trial, which is Table I's point).
    #[must_use]
    pub fn rows_with(self, with_v1: bool) -> Vec<(Algorithm, usize)> {
        let each_l = |a: Algorithm, ls: &[usize]| ls.iter().map(move |&l| (a, l)).collect::<Vec<_>>();
        match self {
            Self::Table1 => [
                each_l(Algorithm::DmvPhdSlam, &[0, 1, 2]),
                if with_v1 { each_l(Algorithm::DmvPhdSlamV1, &[0, 1, 2]) } else { Vec::new() },
                each_l(Algorithm::DFastSlam, &[0, 1, 2]),
                vec![(Algorithm::CEkfSlam, 0)],
            ]
            .concat(),
            Self::Table1KnownAssociation => [
                each_l(Algorithm::DmvPhdSlam, &[0, 1, 2]),
                each_l(Algorithm::DFastSlamKa, &[0, 1, 2]),
                vec![(Algorithm::CEkfSlamKa, 0)],
            ]
            .concat(),
            Self::Table2 => [each_l(Algorithm::DmvPhdSlam, &[0, 1]), each_l(Algorithm::DFastSlamKa, &[0, 1])].concat(),
        }
    }

    /// The schema tag of the JSON.
    #[must_use]
    pub const fn schema(self) -> &'static str {
        match self {
            Self::Table1 | Self::Table1KnownAssociation => TABLE1_SCHEMA,
            Self::Table2 => TABLE2_SCHEMA,
        }
    }

    /// The heading of the printed table.
    #[must_use]
    pub const fn title(self) -> &'static str {
        match self {
            Self::Table1 => "Table I (unknown association, cluttered measurements)",
            Self::Table1KnownAssociation => "Fig. 5(b) setting (known association, clutter-free measurements)",
            Self::Table2 => "Table II (UTIAS MRCLAM)",
        }
    }
}

/// The paper's figures of one row (`None`: the paper gives none).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PaperFigures {
    pub local_slam_s: Option<f64>,
    pub fusion_s: Option<f64>,
    pub localization_error_m: Option<f64>,
    pub ospa_m: Option<f64>,
    pub comm_bytes: Option<f64>,
}

impl From<PaperColumn> for PaperFigures {
    fn from(c: PaperColumn) -> Self {
        let finite = |x: f64| Some(x).filter(|x| x.is_finite());
        Self {
            local_slam_s: finite(c.0),
            fusion_s: c.1,
            localization_error_m: finite(c.2),
            ospa_m: finite(c.3),
            comm_bytes: c.4,
        }
    }
}

/// One row: an algorithm at one L over all trials.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableRow {
    pub algorithm: String,
    /// The `--algorithm` name.
    pub cli_name: String,
    /// L (0 for a centralised algorithm: no consensus).
    pub consensus_steps: usize,
    pub centralised: bool,
    /// Our means over vehicles, steps and trials (times in ms, as in `dmvslam.report.v1`).
    pub ours: Summary,
    pub per_trial: Vec<TrialSummary>,
    /// The paper's figures for the same row (seconds, metres, bytes), when it has them.
    pub paper: Option<PaperFigures>,
}

/// A whole table (`--json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table {
    pub schema: String,
    pub kind: TableKind,
    pub scenario: String,
    /// The scenario seed; trial k draws from the streams (seed, k), and vehicle r of trial k
    /// seeds its RNG with `vehicle_seed(seed, k, r)`.
    pub seed: u64,
    pub trials: usize,
    /// The trial indices run (0..trials).
    pub trial_ids: Vec<u64>,
    pub steps: usize,
    pub vehicles: usize,
    /// Clutter intensity κ of the simulated world (the scenario's; 0 for `--no-clutter`).
    pub clutter_intensity: Option<f64>,
    pub ospa: OspaParams,
    pub rows: Vec<TableRow>,
    pub notes: Vec<String>,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct TableOptions {
    pub kind: TableKind,
    /// The scenario as loaded (seed and steps already overridden); for
    /// [`TableKind::Table1KnownAssociation`] its clutter is switched off here.
    pub scenario: Scenario,
    pub trials: usize,
    /// Table I with DMV-PHD-SLAM-V1 ([`TableKind::rows_with`]).
    pub with_v1: bool,
}

/// Runs every row of `opts.kind` over `opts.trials` trials; `progress(row)` is called once per
/// completed step of any trial of that row.
///
/// # Errors
/// The first [`AlgorithmError`] of any row (an algorithm that cannot run on the scenario, or
/// rejected inputs).
pub fn run_table(opts: &TableOptions, progress: Option<&(dyn Fn(usize) + Sync)>) -> Result<Table, AlgorithmError> {
    let mut s = opts.scenario.clone();
    if opts.kind == TableKind::Table1KnownAssociation {
        s.world.clutter_intensity = 0.0;
    }
    let rows = opts.kind.rows_with(opts.with_v1);
    let sims: Vec<SimRun> = (0..opts.trials as u64).into_par_iter().map(|t| trial_inputs(&s, t)).collect();
    let jobs: Vec<(usize, u64)> = (0..rows.len()).flat_map(|r| (0..opts.trials as u64).map(move |t| (r, t))).collect();
    let results: Vec<ScoredTrial> = jobs
        .par_iter()
        .map(|&(r, t)| {
            let (algorithm, l) = rows[r];
            let tick = move || {
                if let Some(p) = progress {
                    p(r);
                }
            };
            run_algorithm_trial(algorithm, &s, &sims[t as usize], t, l, Some(&tick))
        })
        .collect::<Result<_, _>>()?;
    let table_rows = rows
        .iter()
        .enumerate()
        .map(|(r, &(algorithm, l))| {
            let scores: Vec<_> =
                jobs.iter().zip(&results).filter(|((row, _), _)| *row == r).map(|(_, res)| res.scores()).collect();
            let report = summarise_scores(&s, l, "in-process", &scores);
            TableRow {
                algorithm: algorithm.name().to_string(),
                cli_name: algorithm.cli_name(),
                consensus_steps: l,
                centralised: algorithm.is_centralised(),
                ours: report.summary,
                per_trial: report.per_trial,
                paper: paper_column(algorithm.name(), &opts.scenario.name, l).map(PaperFigures::from),
            }
        })
        .collect();
    let mut notes = Vec::new();
    match opts.kind {
        TableKind::Table1KnownAssociation => notes.push(
            "clutter off in the simulated world (the filters keep their clutter model); the paper gives Fig. 5(b) \
             as a plot only, so there are no paper figures to put beside these rows"
                .to_string(),
        ),
        TableKind::Table2 => {
            notes.push("the paper gives no OSPA for D-FastSLAM-KA on MRCLAM".to_string());
        }
        TableKind::Table1 if !opts.with_v1 => notes.push(
            "DMV-PHD-SLAM-V1 (the paper's second group of columns) not run: `--with-v1` adds its rows \
             (minutes per trial)"
                .to_string(),
        ),
        TableKind::Table1 => {}
    }
    notes.push(
        "times are wall times on this machine with every row and trial sharing its cores (rayon); \
         communication in the paper's convention (6 reals of 4 bytes per component or landmark)"
            .to_string(),
    );
    notes.push("the baselines start with empty maps (no scan at the initial pose)".to_string());
    if let Some(d) = &s.dataset {
        notes.push(format!("dataset {} from {}", d.kind, d.dir.display()));
        notes.extend(d.team.notes.iter().cloned());
    }
    Ok(Table {
        schema: opts.kind.schema().to_string(),
        kind: opts.kind,
        scenario: s.name.clone(),
        seed: s.seed,
        trials: opts.trials,
        trial_ids: (0..opts.trials as u64).collect(),
        steps: s.steps,
        vehicles: s.vehicles.len(),
        clutter_intensity: s.dataset.is_none().then_some(s.world.clutter_intensity),
        ospa: ospa_params(&s),
        rows: table_rows,
        notes,
    })
}

fn cell(x: Option<f64>, decimals: usize) -> String {
    x.filter(|x| x.is_finite()).map_or_else(|| "—".to_string(), |x| format!("{x:.decimals$}"))
}

impl Table {
    /// The table as text: one line per row, each metric as "ours" and "paper" columns.
    #[must_use]
    pub fn text(&self) -> String {
        let mut out = format!(
            "{}: scenario {}, {} vehicles, {} steps, {} trial(s) (0..{}) from seed {}{}\n",
            self.kind.title(),
            self.scenario,
            self.vehicles,
            self.steps,
            self.trials,
            self.trials,
            self.seed,
            self.clutter_intensity.map_or_else(String::new, |k| format!(", clutter κ = {k}")),
        );
        out.push_str(&format!(
            "per recursion and vehicle; OSPA c = {} m, p = {}; times in s\n",
            self.ospa.cutoff_m, self.ospa.order
        ));
        let heads = ["local SLAM [s]", "fusion [s]", "loc. error [m]", "OSPA [m]", "comm [Byte]"];
        out.push_str(&format!("{:<16} {:>2}", "", ""));
        for h in heads {
            out.push_str(&format!(" | {h:^19}"));
        }
        out.push('\n');
        out.push_str(&format!("{:<16} {:>2}", "algorithm", "L"));
        for _ in heads {
            out.push_str(&format!(" | {:>9} {:>9}", "ours", "paper"));
        }
        out.push('\n');
        for r in &self.rows {
            let s = &r.ours;
            let p = r.paper.as_ref();
            let l = if r.centralised { "—".to_string() } else { r.consensus_steps.to_string() };
            let distributed = !r.centralised && r.consensus_steps > 0;
            let cols = [
                // seconds, as the paper's; to the microsecond, since ours are fractions of a
                // millisecond
                (cell(Some(s.local_slam_ms_per_step / 1e3), 6), cell(p.and_then(|p| p.local_slam_s), 2)),
                (cell(distributed.then_some(s.fusion_ms_per_step / 1e3), 6), cell(p.and_then(|p| p.fusion_s), 2)),
                (cell(Some(s.localization_error_m), 2), cell(p.and_then(|p| p.localization_error_m), 2)),
                (cell(Some(s.ospa_m), 2), cell(p.and_then(|p| p.ospa_m), 2)),
                (cell(distributed.then_some(s.comm_bytes_per_step_paper), 1), cell(p.and_then(|p| p.comm_bytes), 1)),
            ];
            out.push_str(&format!("{:<16} {l:>2}", r.algorithm));
            for (ours, paper) in cols {
                out.push_str(&format!(" | {ours:>9} {paper:>9}"));
            }
            out.push('\n');
        }
        for n in &self.notes {
            out.push_str(&format!("note: {n}\n"));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_follow_the_papers_columns() {
        let names = |k: TableKind| k.rows().iter().map(|(a, l)| format!("{}/{l}", a.cli_name())).collect::<Vec<_>>();
        assert_eq!(
            names(TableKind::Table1),
            [
                "dmv-phd-slam/0",
                "dmv-phd-slam/1",
                "dmv-phd-slam/2",
                "d-fastslam/0",
                "d-fastslam/1",
                "d-fastslam/2",
                "c-ekf-slam/0"
            ]
        );
        assert!(TableKind::Table1KnownAssociation.rows().iter().skip(3).all(|(a, _)| a.known_association()));
        let with_v1 = TableKind::Table1.rows_with(true);
        assert_eq!(with_v1.len(), 10);
        assert_eq!(
            with_v1[3..6],
            [(Algorithm::DmvPhdSlamV1, 0), (Algorithm::DmvPhdSlamV1, 1), (Algorithm::DmvPhdSlamV1, 2)]
        );
        assert_eq!(TableKind::Table2.rows_with(true), TableKind::Table2.rows(), "V1 is a Table I row only");
        assert_eq!(
            names(TableKind::Table2),
            ["dmv-phd-slam/0", "dmv-phd-slam/1", "d-fastslam-ka/0", "d-fastslam-ka/1"]
        );
    }

    #[test]
    fn paper_figures_map_missing_values_to_none() {
        let f = PaperFigures::from((0.03, None, 0.21, f64::NAN, None));
        assert_eq!(f.local_slam_s, Some(0.03));
        assert_eq!(f.localization_error_m, Some(0.21));
        assert_eq!(f.ospa_m, None);
        assert_eq!(f.fusion_s, None);
    }

    /// A short Table I on two trials: every row present with finite scores, the paper's figures
    /// beside them, and the algorithms' scores not all alike.
    #[test]
    fn a_short_table1_has_every_row_scored() {
        let mut s = dmv_scenarios::load("paper-sim").unwrap();
        s.steps = 6;
        s.filter.particles = 5;
        let t =
            run_table(&TableOptions { kind: TableKind::Table1, scenario: s, trials: 2, with_v1: false }, None).unwrap();
        assert_eq!(t.rows.len(), 7);
        assert_eq!(t.trial_ids, [0, 1]);
        for r in &t.rows {
            assert!(r.ours.localization_error_m.is_finite() && r.ours.ospa_m.is_finite(), "{}", r.algorithm);
            assert_eq!(r.per_trial.len(), 2);
            assert!(r.paper.is_some(), "{}", r.algorithm);
        }
        let text = t.text();
        assert!(text.contains("C-EKF-SLAM") && text.contains("12.08") && text.contains("3.97"), "{text}");
        // times in seconds to the microsecond: a step of a fraction of a millisecond is not 0.0000
        let local_s = format!("{:.6}", t.rows[0].ours.local_slam_ms_per_step / 1e3);
        assert!(local_s.len() == 8 && text.contains(&local_s), "{local_s} in {text}");
        let first = t.rows[0].ours.localization_error_m;
        assert!(t.rows.iter().any(|r| r.ours.localization_error_m != first));
    }
}
