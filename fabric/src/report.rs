//! The run report (`--report FILE`, schema `dmvslam.report.v1`), shared by `run` and `launch`,
//! and the summary table printed in the shape of the paper's Table I.

use serde::{Deserialize, Serialize};

/// The report schema tag.
pub const SCHEMA: &str = "dmvslam.report.v1";

/// OSPA parameters used for every map score.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OspaParams {
    pub cutoff_m: f64,
    pub order: u32,
}

/// Means over vehicles, steps and trials.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct Summary {
    /// Mean position error of the pose estimate (the EAP pose (7) by default,
    /// `FilterConfig::estimate`) \[m\].
    #[serde(deserialize_with = "nullable::f64")]
    pub localization_error_m: f64,
    /// Root mean square of the position error \[m\].
    #[serde(deserialize_with = "nullable::f64")]
    pub localization_rmse_m: f64,
    /// Mean OSPA between the extracted and the true map \[m\].
    #[serde(deserialize_with = "nullable::f64")]
    pub ospa_m: f64,
    /// Mean wall time of one local step per vehicle \[ms\].
    pub local_slam_ms_per_step: f64,
    /// Mean wall time of the fusion (all L iterations: computing the broadcast estimate and
    /// fusing the neighbours' maps) per vehicle per step \[ms\].
    pub fusion_ms_per_step: f64,
    /// Mean bytes broadcast per vehicle per step in our wire layout.
    pub comm_bytes_per_step: f64,
    /// The same in the paper's convention (4-byte reals, 6 per component).
    pub comm_bytes_per_step_paper: f64,
    /// Mean number of landmarks inside a vehicle's FoV per step (truth).
    pub landmarks_in_view_per_step: f64,
    /// Mean number of links per step.
    pub links_per_step: f64,
    /// Mean number of components in a vehicle's estimated map.
    pub map_components: f64,
    /// Fraction of steps on which a vehicle resampled.
    pub resample_rate: f64,
}

/// Per-vehicle results (first trial for the final values).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleReport {
    pub id: usize,
    /// Mean over steps and trials \[m\].
    #[serde(deserialize_with = "nullable::f64")]
    pub localization_error_m: f64,
    /// Mean over steps and trials \[m\].
    #[serde(deserialize_with = "nullable::f64")]
    pub ospa_m: f64,
    /// OSPA at the final step of the first trial \[m\].
    #[serde(deserialize_with = "nullable::f64")]
    pub final_ospa_m: f64,
    pub final_map: Vec<[f64; 2]>,
    pub final_pose: [f64; 3],
    pub true_final_pose: [f64; 3],
    /// Step at which the agent died (multi-process runs only).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub died_at_step: Option<usize>,
}

/// Per-step series of the first trial, for plots and scripted checks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct Series {
    /// Links up at each step.
    pub links: Vec<usize>,
    /// Landmarks inside the FoV of each vehicle at each step: `[step][vehicle]`.
    pub landmarks_in_view: Vec<Vec<usize>>,
    /// Position error `[step][vehicle]` \[m\]; `null` where there is no truth (datasets).
    #[serde(deserialize_with = "nullable::series")]
    pub localization_error_m: Vec<Vec<f64>>,
    /// OSPA `[step][vehicle]` \[m\]; `null` without landmark truth (Victoria Park).
    #[serde(deserialize_with = "nullable::series")]
    pub ospa_m: Vec<Vec<f64>>,
}

/// Per-trial summaries.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialSummary {
    pub trial: u64,
    #[serde(deserialize_with = "nullable::f64")]
    pub localization_error_m: f64,
    #[serde(deserialize_with = "nullable::f64")]
    pub ospa_m: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub final_map: Vec<[f64; 2]>,
}

/// The whole report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub schema: String,
    pub scenario: String,
    pub mode: String,
    pub seed: u64,
    pub consensus_steps: usize,
    pub trials: usize,
    /// The first trial's index (`run --first-trial`); `vehicles`, `truth` and `series` are
    /// that trial's.
    #[serde(default)]
    pub first_trial: u64,
    pub steps: usize,
    pub summary: Summary,
    pub ospa: OspaParams,
    pub vehicles: Vec<VehicleReport>,
    pub truth: Truth,
    pub per_trial: Vec<TrialSummary>,
    pub series: Series,
    /// Free-form notes (e.g. agents that died in a multi-process run).
    #[serde(default)]
    pub notes: Vec<String>,
    /// How the links became the weights of each consensus iteration (the scenario's
    /// `consensus_weights` resolved for L, `WeightRule::per_iteration`; reports written before
    /// the key existed were all Metropolis, the default).
    #[serde(default)]
    pub consensus_weights: dmv_agent::WeightRule,
    /// The estimator when it is not DMV-PHD-SLAM (`run --algorithm`, see
    /// `crate::algorithms::Algorithm::name`); absent for DMV-PHD-SLAM.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub algorithm: Option<String>,
}

/// One column of the paper's Table I: (local s, fusion s, localization m, OSPA m, comm bytes).
pub type PaperColumn = (f64, Option<f64>, f64, f64, Option<f64>);

/// The paper's Table I figures for DMV-PHD-SLAM, indexed by L = 0, 1, 2.
pub const PAPER_TABLE_I: [PaperColumn; 3] = [
    (0.59, None, 3.97, 17.39, None),
    (0.71, Some(0.35), 2.61, 12.31, Some(1587.9)),
    (0.78, Some(0.68), 2.56, 12.19, Some(3121.5)),
];

/// The paper's Table II (UTIAS MRCLAM), DMV-PHD-SLAM, L = 0, 1.
pub const PAPER_TABLE_II: [PaperColumn; 2] =
    [(0.07, None, 0.21, 0.60, None), (0.09, Some(0.02), 0.14, 0.19, Some(357.2))];

/// The paper's Table III (Victoria Park), L = 0, 1 (no OSPA: no landmark truth).
pub const PAPER_TABLE_III: [PaperColumn; 2] =
    [(1.76, None, 2.44, f64::NAN, None), (2.79, Some(0.27), 1.85, f64::NAN, Some(2748.3))];

/// The paper's Table I figures for D-FastSLAM, L = 0, 1, 2.
pub const PAPER_TABLE_I_D_FASTSLAM: [PaperColumn; 3] = [
    (0.18, None, 12.08, 17.19, None),
    (0.29, Some(2.36), 7.81, 15.92, Some(2561.6)),
    (0.31, Some(4.84), 7.44, 15.88, Some(5194.7)),
];

/// The paper's Table I figures for DMV-PHD-SLAM-V1, L = 0, 1, 2.
pub const PAPER_TABLE_I_V1: [PaperColumn; 3] = [
    (116.22, None, 4.37, 18.72, None),
    (110.75, Some(3.33), 2.78, 13.06, Some(3696.1)),
    (112.06, Some(6.30), 2.64, 12.86, Some(7322.6)),
];

/// The paper's Table I figures for C-EKF-SLAM (centralised: any L).
pub const PAPER_TABLE_I_C_EKF_SLAM: PaperColumn = (0.02, None, 11.39, 14.78, None);

/// The paper's Table II (UTIAS MRCLAM), D-FastSLAM-KA, L = 0, 1 (no OSPA given).
pub const PAPER_TABLE_II_D_FASTSLAM_KA: [PaperColumn; 2] =
    [(0.03, None, 0.21, f64::NAN, None), (0.03, Some(0.02), 0.13, f64::NAN, Some(284.6))];

/// The paper's figures for `algorithm` (its paper name) on `scenario` with L = `l`, when the
/// paper reports that combination (Tables I-III).
#[must_use]
pub fn paper_column(algorithm: &str, scenario: &str, l: usize) -> Option<PaperColumn> {
    match (algorithm, scenario) {
        ("DMV-PHD-SLAM", "paper-sim") => PAPER_TABLE_I.get(l).copied(),
        ("DMV-PHD-SLAM", "mrclam") => PAPER_TABLE_II.get(l).copied(),
        ("DMV-PHD-SLAM", "victoria-park") => PAPER_TABLE_III.get(l).copied(),
        ("DMV-PHD-SLAM-V1", "paper-sim") => PAPER_TABLE_I_V1.get(l).copied(),
        ("D-FastSLAM", "paper-sim") => PAPER_TABLE_I_D_FASTSLAM.get(l).copied(),
        ("C-EKF-SLAM", "paper-sim") => Some(PAPER_TABLE_I_C_EKF_SLAM),
        ("D-FastSLAM-KA", "mrclam") => PAPER_TABLE_II_D_FASTSLAM_KA.get(l).copied(),
        _ => None,
    }
}

impl Report {
    /// "N trial(s) from seed S", naming the trials when they do not start at 0.
    #[must_use]
    pub fn trial_span(&self) -> String {
        let (n, k) = (self.trials, self.first_trial);
        match (k, n) {
            (0, _) => format!("{n} trial(s) from seed {}", self.seed),
            (_, 1) => format!("1 trial (trial {k}) from seed {}", self.seed),
            _ => format!("{n} trials ({k}-{}) from seed {}", k + n as u64 - 1, self.seed),
        }
    }

    /// " (Metropolis weights)" or " (Laplacian weights, ε = 0.0625)" after L when there is
    /// consensus (L ≥ 1), empty at L = 0, where no weight is used.
    #[must_use]
    pub fn weights_label(&self) -> String {
        if self.consensus_steps == 0 {
            return String::new();
        }
        format!(" ({})", self.consensus_weights)
    }

    /// The summary as a text table shaped like the paper's Table I, with the paper's column
    /// for the same algorithm and L beside ours when the paper has one ([`paper_column`]).
    #[must_use]
    pub fn table(&self) -> String {
        let s = &self.summary;
        let l = self.consensus_steps;
        let algorithm = self.algorithm.as_deref().unwrap_or("DMV-PHD-SLAM");
        let paper = paper_column(algorithm, &self.scenario, l);
        let paper = paper.as_ref();
        let fmt_opt = |v: Option<f64>, scale: f64| {
            v.filter(|x| x.is_finite()).map_or("—".to_string(), |x| format!("{:.2}", x * scale))
        };
        let fmt2 = |x: f64| if x.is_finite() { format!("{x:.2}") } else { "—".to_string() };
        let mut out = String::new();
        out.push_str(&format!(
            "{algorithm}, scenario {}, {} mode, L = {}{}, {}, {} steps\n",
            self.scenario,
            self.mode,
            self.consensus_steps,
            self.weights_label(),
            self.trial_span(),
            self.steps
        ));
        out.push_str(&format!("{:<38} {:>12} {:>12}\n", "(per recursion, per vehicle)", "ours", "paper"));
        let rows: [(&str, String, String); 6] = [
            (
                "Local SLAM computing time [ms]",
                format!("{:.3}", s.local_slam_ms_per_step),
                fmt_opt(paper.map(|p| p.0), 1e3),
            ),
            (
                "Map fusion computing time [ms]",
                format!("{:.3}", s.fusion_ms_per_step),
                fmt_opt(paper.and_then(|p| p.1), 1e3),
            ),
            ("Vehicle localization error [m]", fmt2(s.localization_error_m), fmt_opt(paper.map(|p| p.2), 1.0)),
            ("OSPA [m]", fmt2(s.ospa_m), fmt_opt(paper.map(|p| p.3), 1.0)),
            (
                "Communication burden [Byte] (paper)",
                format!("{:.1}", s.comm_bytes_per_step_paper),
                fmt_opt(paper.and_then(|p| p.4), 1.0),
            ),
            ("Communication burden [Byte] (wire)", format!("{:.1}", s.comm_bytes_per_step), "—".to_string()),
        ];
        for (name, ours, theirs) in rows {
            out.push_str(&format!("{name:<38} {ours:>12} {theirs:>12}\n"));
        }
        out.push_str(&format!(
            "landmarks in view per vehicle-step {:.2}, links per step {:.2}, map components {:.1}\n",
            s.landmarks_in_view_per_step, s.links_per_step, s.map_components
        ));
        for n in &self.notes {
            out.push_str(&format!("note: {n}\n"));
        }
        out
    }
}

/// Reading back the scores a report writes as `null` (NaN: not scored, see
/// `crate::inprocess::score`).
mod nullable {
    use serde::{Deserialize, Deserializer};

    pub fn f64<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    pub fn series<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec<f64>>, D::Error> {
        let rows = Vec::<Vec<Option<f64>>>::deserialize(d)?;
        Ok(rows.into_iter().map(|r| r.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect()).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unscored_values_are_written_null_and_read_back_nan() {
        let v = TrialSummary { trial: 3, localization_error_m: f64::NAN, ospa_m: 1.5 };
        let text = serde_json::to_string(&v).unwrap();
        assert_eq!(text, r#"{"trial":3,"localization_error_m":null,"ospa_m":1.5}"#);
        let back: TrialSummary = serde_json::from_str(&text).unwrap();
        assert!(back.localization_error_m.is_nan());
        assert_eq!(back.ospa_m, 1.5);
        let s = Series { links: vec![1], ospa_m: vec![vec![f64::NAN, 2.0]], ..Series::default() };
        let back: Series = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert!(back.ospa_m[0][0].is_nan());
        assert_eq!(back.ospa_m[0][1], 2.0);
    }

    fn report_with(consensus_steps: usize, consensus_weights: dmv_agent::WeightRule) -> Report {
        Report {
            schema: SCHEMA.to_string(),
            scenario: "paper-sim".into(),
            mode: "in-process".into(),
            seed: 1,
            consensus_steps,
            trials: 1,
            first_trial: 0,
            steps: 3,
            summary: Summary::default(),
            ospa: OspaParams { cutoff_m: 20.0, order: 2 },
            vehicles: Vec::new(),
            truth: Truth { final_map: Vec::new() },
            per_trial: Vec::new(),
            series: Series::default(),
            notes: Vec::new(),
            consensus_weights,
            algorithm: None,
        }
    }

    /// The header names the weight rule after L when there is consensus, and a report written
    /// before the key existed reads back as Metropolis (the only rule then).
    #[test]
    fn the_weight_rule_is_named_and_defaults_to_metropolis() {
        use dmv_agent::WeightRule;
        let header = |r: &Report| r.table().lines().next().unwrap().to_string();
        assert_eq!(
            header(&report_with(1, WeightRule::Laplacian(0.0625))),
            "DMV-PHD-SLAM, scenario paper-sim, in-process mode, L = 1 (Laplacian weights, ε = 0.0625), 1 trial(s) from seed 1, 3 steps"
        );
        assert!(header(&report_with(2, WeightRule::Metropolis)).contains("L = 2 (Metropolis weights), 1 trial"));
        assert!(header(&report_with(0, WeightRule::Laplacian(0.1))).contains("L = 0, 1 trial"), "no weights at L = 0");
        let mut json = serde_json::to_value(report_with(1, WeightRule::Laplacian(0.0625))).unwrap();
        assert_eq!(json["consensus_weights"], serde_json::json!({ "laplacian": 0.0625 }));
        json.as_object_mut().unwrap().remove("consensus_weights");
        let old: Report = serde_json::from_value(json).unwrap();
        assert_eq!(old.consensus_weights, WeightRule::Metropolis);
    }
}
