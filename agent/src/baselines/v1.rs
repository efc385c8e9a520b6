//! DMV-PHD-SLAM-V1, the paper's own earlier version (its ref. \[47\]), as a
//! [`DistributedEstimator`]: DMV-PHD-SLAM's [`Vehicle`] (same Rao-Blackwellized particles,
//! motion model, pose proposal, GM-PHD correction (16), reweighting (6), estimates and
//! resampling) with one difference, the map prior: every particle starts from an uninformative
//! flat PHD represented by a grid of Gaussian components, and there is no uniform term Δ (no Δ
//! birth (27), Δ = 0 in (48)-(51); in the fusion (40)-(41) a map's density where it holds no
//! component is the floor its pruning leaves, "The pruning floor" below).
//!
//! # What the paper says
//! - Section II (after \[47\]): V1 "initializ\[es\] each SLAM agent by an uninformative (flat) map
//!   PHD, which is approximately represented by a GM containing a large number of GCs. In this
//!   way, the map PHD outside the FoV of each vehicle is no longer null, and landmarks outside
//!   the common FoV could be properly preserved after KLF." Its drawbacks: "heavy computational
//!   burden", and the PHD "tends to become extremely small (even null because of the pruning
//!   strategy …)" where a landmark in the FoV was not detected.
//! - Section VII-A, before the observations on Table I: "the initial map PHD (see \[47, eqs.
//!   (37)–(40)\]) is constructed by dividing the map space into 180 bins of size 5 × 5 m², and
//!   the scalar β in \[47, eq. (40)\] is chosen as β = 1.8. In the fusion part of
//!   DMV-PHD-SLAM-V1, the strategy introduced in Remark 4 is adopted."
//! - Remark 4 (Section VI-A): matched pairs whose distance (45) is "sufficiently close to zero"
//!   are copied into the fused PHD instead of being fused.
//! - Table I: V1 local SLAM 116.22 / 110.75 / 112.06 s per recursion (L = 0, 1, 2) against 0.59 /
//!   0.71 / 0.78 s, fusion 3.33 / 6.30 s against 0.35 / 0.68 s, localization 4.37 / 2.78 / 2.64 m
//!   against 3.97 / 2.61 / 2.56 m, communication 3696.1 / 7322.6 bytes against 1587.9 / 3121.5.
//!
//! # What we had to infer (\[47\] is not in `../shared/paper`)
//! - **The grid.** "180 bins of size 5 × 5 m²" cannot tile the 900 × 900 m² area of Section VII-A
//!   (180 bins cover 4 500 m²); 900 / 5 = 180 bins *per axis* does, so we read it as a 180 × 180
//!   grid: 32 400 components per particle, one at each bin centre ([`Grid`]).
//! - **β.** \[47, eq. (40)\] is not available. We read β as the one free shape parameter of the
//!   grid: the covariance of each component is `β b²/12 · I`, the moment-matched Gaussian of the
//!   uniform density on a b × b bin (variance b²/12 per axis) inflated by β so that neighbouring
//!   components overlap into a nearly flat sum. With b = 5 m, β = 1.8: P = 3.75 I m², and by
//!   Poisson summation the sum of the grid, in the interior, is `ρ θ(x) θ(y)` with
//!   `θ = 1 ± 2 e^(−2π² β/12) + …`: 1.218 ρ at bin centres, 0.804 ρ at bin corners (see the tests).
//! - **The level ρ of the flat PHD** (the component weight `ρ b²`) is the map's density, the
//!   expected number of landmarks per unit area (85 / 900² on paper-sim; `dmv_fabric`'s
//!   `v1_grid` takes landmark count / area), so the grid integrates to ρ × area = 85, the
//!   expected landmark count: births come from grid components updated by detections ((16)
//!   term b) instead of the Δ term c) of (48). It is not DMV-PHD-SLAM's Δ where a scenario sets
//!   that lower (paper-sim's Δ is the density of landmarks not yet detected in the FoV, which
//!   the grid models by itself: a bin in view loses `(1 − P_D)` of its weight at every scan).
//!   A reading in which β fixes the integral instead (1.8 landmarks in all) gives a flat level
//!   of 2.2·10⁻⁶ m⁻², whose births (`P_D ρ r ≪ κ`) could not compete with the clutter;
//!   [`GridConfig`] keeps ρ and β separate so either can be set.
//! - **Δ = 0** in the correction: the Δ birth of (48 c) has weight 0 (dropped by the pruning).
//!   In the fusion, the Δ of (40)-(41) is the pruning floor `T_P / b²` (below, since 2026-12-24;
//!   before, Δ = 0 there too, so (40)-(41) gave unmatched components weight `· 0^(1−π) = 0`, plain
//!   GCI of the two mixtures). Where one vehicle has explored and the other has not, the explorer's
//!   landmarks are matched with the other's grid components, whose flat density plays the part
//!   of Δ in (40)-(41); where neither has looked, the two grids are identical and Remark 4
//!   copies them (distance (45) exactly 0 ≤ `consensus_epsilon`). The other fusion settings
//!   (gate, pairing, own-unmatched rule) are DMV-PHD-SLAM's.
//! - **A grid component in the fusion is the flat density it stands for** (2026-12-22,
//!   [`crate::fusion::FlatPrior`], set by [`v1_filter_config`]): grid cells are never multiplied
//!   in (47); a landmark left unmatched that is gated with a grid cell of the other map takes
//!   the cell's level ℓ = w / b² as the Δ of (40)-(41), whether or not that cell is also a
//!   Remark 4 copy; a grid cell left unmatched meets the other map's floor as a flat density and
//!   stays a cell ([`crate::fusion::FlatPrior::fused_cell`]). Multiplied with that one Gaussian,
//!   the landmark moved towards the bin's centre
//!   at every fusion (by up to ~0.3 m with 3.75 m² cells; [`crate::fusion`]'s `flat` module has
//!   the arithmetic). A grid cell is told from a landmark by its covariance, which the correction
//!   keeps for a missed cell and changes for a detected one.
//! - **A grid cell does not hold off an import** (2026-12-22, [`crate::fusion::ImportConfig`]): the
//!   neighbour's confirmed landmarks outside the collective field of view are imported where the
//!   vehicle holds no landmark, and a grid cell is the prior, not a landmark. Before, every such
//!   landmark was gated with some cell (a cell's 3.75 m² reaches the whole bin), so V1 imported
//!   nothing; now its OSPA at L = 1 falls from 16.52 to 11.05 m (table below).
//! - **The grid's shape is a scenario key**, `[filter.v1_grid]` `bin` and `beta` (the paper's 5 m
//!   and 1.8 by default), since β's meaning is our reading; see "Measured" for what it changes.
//! - **J_max.** The paper gives only T_P and T_M; our reducer also caps the component count
//!   (`reducer.max_components`, 2 000 for DMV-PHD-SLAM), which would cut the grid. V1 raises the
//!   cap by the grid size.
//! - **Communication.** Table I's 3696 bytes per recursion for V1 is ~154 components of 24 bytes,
//!   far fewer than the untouched grid; \[47\] must not send the untouched grid, but the paper does
//!   not say how the receiver then tells "not sent" from "explored and empty" (which GCI turns into
//!   zero). We broadcast the estimate by DMV-PHD-SLAM's rule (components at or above
//!   `broadcast_threshold`), grid included, so our V1 messages are large.
//! - **The broadcast frame variance** (not in the paper, DMV-PHD-SLAM's
//!   `broadcast_frame_variance`; since 2026-12-24): V1 widens the landmarks it sends by the
//!   scenario's variance, as DMV-PHD-SLAM does, and sends its grid cells as they are (they stand
//!   for the flat prior, which a frame error does not move, and the receiver tells them by their
//!   covariance). It does not take a scenario's `broadcast_estimate` ("The broadcast frame
//!   variance" at the end of this section has both measured).
//!
//! # Cost
//! A component outside a particle's field of view is copied unchanged by the correction (16), so
//! the per-step work on the untouched grid is a distance test and a copy per component; grid
//! components in the FoV drop to `(1 − P_D)² ρ b² < T_P` after two scans that miss them and are
//! pruned, so explored areas hold only landmark components. Particles share their maps (`Arc`)
//! until their first correction. The EAP estimate (9) sums the grid components of all particles
//! (untouched, missed or lowered by fusion: a cell's mean and covariance, any weight) cell by
//! cell before pruning and merging (a sum of identical Gaussians is that
//! Gaussian with the summed weight: exact), instead of handing M × 32 400 components to the
//! reducer. [`super::team::DistributedTeam`] has every vehicle with a neighbour broadcast in
//! every consensus iteration (one nobody hears sends the empty `unheard` map), so at L ≥ 1 this
//! estimate (a few hundred ms for 100 particles) is paid at every linked step, timed as fusion.
//!
//! # Measured (paper-sim, trial 0, `examples/baselines.rs`, release, 2 shared cores)
//! `--only dmv-phd-slam,v1 --l 0`: local time per vehicle and step 246 ms against 3.5 ms for
//! DMV-PHD-SLAM over 200 steps, 273 ms against 4.8 ms over 400, 247 ms against 4.7 ms over all
//! 720 (the paper: 116.22 s against 0.59 s); over the 720 steps localization 3.32 m against
//! 6.61 m, OSPA 16.22 m against 17.42 m, 32.5 landmarks against 105.5. At L = 1 over 200 steps (links from step 119) V1's maps collapse to about 2
//! extracted landmarks per vehicle (DMV-PHD-SLAM: 55). The mechanism (measured on trial 1
//! since, at the end of this section): with Δ = 0, fusion (40)-(41) gives weight 0 to every component the
//! neighbour does not match, which includes a landmark both vehicles hold further apart than
//! the gate (45) allows after their pose errors, and an area explored by either vehicle has no
//! grid left to birth it again (the loss Section II describes for V1). The paper's V1 (L = 1:
//! 2.78 m, OSPA 13.06 m) does not show it; we have not found what \[47\] does, but the pruning
//! floor (at the end of this section) is a reading that does not collapse.
//! A second effect: without Δ, the other's grid component alone scales a transferred landmark,
//! to ~0.013-0.027 depending on its offset from the bin centre (a hand estimate for a landmark
//! of weight 1, P = 0.3 I, π = ½, with the one-to-one pairing), around the extraction
//! threshold 0.02. That second effect is not what empties the maps: with the threshold lowered
//! to 0.005 (`dmvslam run --algorithm dmv-phd-slam-v1 -L 1 --steps 200 --trials 1`, a
//! `[filter] extraction_threshold = 0.005` copy of paper-sim) the final maps held 5, 4, 4, 5
//! landmarks against 4, 3, 3, 4 at 0.02 (79 true), OSPA 18.10 m against 18.18 m, localization
//! 3.13 m both; so the landmark weights fall far below both thresholds, as the Δ = 0 zeroing of
//! unmatched components predicts.
//!
//! Whole runs (2026-12-17, `dmvslam run --algorithm dmv-phd-slam-v1`, 720 steps, release, 2
//! shared cores): L = 0, trials 0-1: localization 1.95 m, OSPA 16.01 m, local 39 ms per
//! vehicle-step, 1.4 GB peak, 115 s wall. L = 1, trials 0-1, the broadcast without a viewpoint
//! (whole-map fusion): 68.8 m, OSPA 19.3 m, fusion 74 ms. With the viewpoint, so that Remark 4's
//! collective-FoV scope applies (the paper: V1 adopts Remark 4), trial 0: 37.3 m, OSPA 18.3 m;
//! the same with `fusion_gate = 30`, which matches the pairs that pose errors carry beyond
//! T_ω = 5 instead of zeroing both: 9.5 m, OSPA 17.4 m.
//!
//! 2026-12-22, `dmvslam run --algorithm dmv-phd-slam-v1 -L N --trials 4` (seed 1, trials 0-3,
//! localization m / OSPA m, per trial in brackets):
//!
//! | | L = 0 | L = 1 | L = 2 |
//! |---|---|---|---|
//! | Gaussian products (before), β = 1.8 | 1.85 / 16.00 | 27.19 / 17.10 (42.5 30.7 33.9 1.7) | |
//! | cells paired one to one (first version), β = 1.8 | | 15.13 / 16.84 (6.4 45.0 2.6 6.6) | 13.96 / 17.08 (9.1 21.8 23.1 1.9) |
//! | cells outside the pairing, β = 1.8 | 1.85 (no fusion) | 5.22 / 16.52 (8.4 4.4 2.0 6.1) | 19.21 / 17.16 (11.4 33.6 21.4 10.4) |
//! | **the same, cells no longer holding off imports (2026-12-22)**, β = 1.8 | 1.85 / 16.00 | **7.17 / 11.05** (8.5 6.3 12.2 1.6) | **9.57 / 11.36** (3.2 31.8 1.6 1.7) |
//! | cells paired one to one, β = 3.24 | | 7.25 / 15.89 (2.6 0.9 23.7 1.8) | |
//! | cells paired one to one, β = 7.2 | 1.70 / 15.99 | 1.95 / 15.50 (1.3 2.2 2.3 2.0) | |
//! | cells outside the pairing, β = 7.2 | | 4.62 / 15.43 (1.3 14.9 1.1 1.2) | |
//! | Gaussian products, β = 7.2 | | 1.64 / 15.44 (1.2 2.1 1.0 2.2) | |
//!
//! All rows with Metropolis weights and Δ = 0 in the fusion. With paper-sim's consensus weights
//! since 2026-12-24 (the Laplacian rule, ε = 0.0625), L = 1, trials 0-5 (`dmvslam run --algorithm
//! dmv-phd-slam-v1 -L 1 [--first-trial 2] --trials 2|4`): 26.7, 13.7, 2.6, 25.3, 13.4, 18.6 m
//! (mean 16.7, OSPA 10.7-12.9 m), against 8.5, 6.3, 12.2, 1.6 m in the bold row (trials 0-3) and
//! 1.85 m at L = 0. Fused against the pruning floor (at the end of this section): 2.68 m,
//! OSPA 9.14 m over trials 0-11; with the broadcast frame variance as well (now): 2.01 m, OSPA
//! 7.30 m.
//!
//! Traced on trial 1 (2026-12-24, `cargo run --release -p dmv-fabric --example v1_trial_diag
//! -- 1 0 470 422 260`, vehicle 0, ε weights): at t = 127-130, with links to vehicles 1 and 3,
//! the fusions remove the 14 untouched grid cells within 10 m of the landmark at (470, 422)
//! from vehicle 0's MAP particle (14 → 11 → 4 → 0; the weight there 0.037, 0.029, 0.043, 0.029,
//! then 0), and its corrections do not touch them. From t = 140 to 151 that landmark is in view
//! at every step and never enters the map: the grid was the only birth. The landmark weight of
//! the MAP particle within 150 m of the vehicle falls from 7.7-12.7 over t = 119-141 to
//! 0.2-4.0 (mean 1.6) over t = 149-198, the heading error grows from −0.02 rad at t = 182 to
//! −0.14 rad at t = 194, and with no links from t = 201 the vehicle drifts on that heading
//! (18.2 m at t = 229, 58.7 m at the end). A unit test pinned that loss down until the pruning
//! floor below (now `a_landmark_where_fusion_lowered_the_grid_is_born_lighter`). It is not the
//! whole failure: a throwaway build that gives V1
//! DMV-PHD-SLAM's measurement births at paper-sim's Δ = 3.8e-6 in the correction (48 c), the
//! fusion keeping Δ = 0, gave at L = 1, trials 0-3, 22.4, 4.2, 34.5, 1.4 m (mean 15.6; L = 0 1.90), no
//! better than without births. Why the Laplacian weights make it worse, by (41) for one neighbour, a
//! landmark of weight 1 and P = 0.3 I arriving over the flat grid at ρ = 85/900²: it weighs
//! `ρ^π (2π)^(1−π) |P|^((1−π)/2) / (1 − π)` = 0.028 with Metropolis weights (π = ½) and 0.0054
//! with ε (π = 0.9375), below the extraction threshold 0.02, while the grid it replaces is
//! gone either way. Sending V1's landmarks with paper-sim's frame variance (4 m², grid cells
//! unwidened) and the MAP particle's map, which made DMV-PHD-SLAM's consensus help, does not
//! change this (a throwaway build, trials 0-5: 4.6, 46.4, 4.2, 20.8, 14.2, 8.6 m, mean 16.5;
//! the variance alone on trials 0-1 2.4 and 58.8, the MAP map alone 2.6 and 39.0).
//!
//! (β = 3.24 and 7.2 through `[filter.v1_grid] beta`, or the throwaway build they were measured
//! with.) So at the paper's β, under our reading of it, V1's consensus now lowers the OSPA
//! (16.00 → 11.05 m at L = 1; the paper: 18.72 → 13.06), but its localization is still worse
//! than no consensus (the paper: 4.37 → 2.78 m). Without the imports, the flat rule was better
//! than the first version at L = 1 but worse at L = 2; with grid components four times as wide
//! it was level with L = 0 on three trials of four, and one trial diverged or not depending on
//! the rule (4 trials are few for a failure this bimodal). What the width changes is not
//! isolated: the births are not it (one landmark seen four times from 100 m ends as one
//! component of the same weight and covariance at β = 1.8, 3.24 and 7.2), and neither is the
//! fusion gate's reach (`fusion_gate = 20` with β = 1.8: 17.75 m).
//! Counted over trial 0 at L = 1 with the first version (`cargo run --release -p dmv-fabric
//! --example v1_fusion_diag`: every fusion, each landmark of weight ≥ 0.5 of a vehicle's MAP
//! particle), fewer than 1 % of the landmarks lose their weight in a fusion at either β (184 of
//! 22 957 at 1.8, 233 of 45 598 at 7.2), but the maps at 1.8 hold half as many (18-22 landmarks
//! per vehicle at the end against 44-49; 31-34 at L = 0).
//!
//! The pruning floor (2026-12-24, [`crate::fusion::FlatPrior::floor`], set by
//! [`v1_filter_config`]). With Δ = 0, where the neighbour has looked and holds nothing, (40)-(41)
//! saw the density 0, so one fusion removed the own grid cells and unmatched landmarks there for
//! any π < 1 (`0^(1−π) = 0`), while with ε a neighbour's landmark arrives at a sixteenth of its
//! weight. The neighbour's PHD there is not 0, though: its correction scaled the cells by
//! (1 − P_D) at each scan and its reducer pruned them below T_P, so it is at most `T_P / b²` =
//! 4·10⁻⁷ m⁻². The fusion takes that floor as the Δ of (40)-(41) (the correction keeps Δ = 0). A
//! grid cell left unmatched meets it as a flat density, `(ℓ + Δ)^π Δ^(1−π) − Δ`, and stays a cell
//! ([`crate::fusion::FlatPrior::fused_cell`]): a paper-sim cell keeps 0.70 of its weight at the
//! first fusion with π = 0.9375 and drops below T_P after 33 (with π = ½: 0.058, and after 3); an
//! unmatched landmark of weight 1, P = 0.3 I, keeps 0.44 with π = 0.9375. A lowered cell still
//! births a landmark, at odds lowered in proportion (two detections make it one, tested).
//! L = 1, ε weights, trials 0-11 (`dmvslam run --algorithm dmv-phd-slam-v1 -L N --trials 6
//! [--first-trial 6]`, release, seed 1):
//!
//! | | L = 0 | L = 1, Δ = 0 in the fusion | L = 1, the floor |
//! |---|---|---|---|
//! | trials 0-5 | 1.99 1.92 1.86 1.64 2.25 2.44 (2.02) | 26.7 13.7 2.6 25.3 13.4 18.6 (16.7) | 2.90 2.74 1.97 1.33 2.66 8.77 (3.40) |
//! | trials 6-11 | 1.58 1.91 1.30 2.61 1.24 2.43 (1.84) | | 1.31 3.58 0.95 2.49 0.82 2.62 (1.96) |
//! | mean, OSPA | 1.93 m, 16.01 m | 16.7 m, 10.7-12.9 m (0-5) | 2.68 m, 9.14 m |
//!
//! Against L = 0 on the same 12 trials: +0.75 ± 0.54 m (lower in 5 of 12; medians 2.55 against
//! 1.92 m), not a measurable difference, and the OSPA lower by 6.87 ± 0.42 m (12 of 12). The
//! paper: 4.37 → 2.78 m, OSPA 18.72 → 13.06 m. Fusion 52 ms and local 38 ms per vehicle-step on
//! trials 0-5 (the run alone on the 2 cores; 94 and 67 ms on trials 6-11, beside a second run).
//! L = 2, trials 0-5 (`-L 2 --trials 6`, 31 min wall beside other runs): 2.8, 2.4, 2.0, 1.6, 2.6,
//! 9.1 m (mean 3.42, OSPA 8.94 m; fusion 146 ms per vehicle-step), against L = 1 +0.02 ± 0.10 m
//! and OSPA −0.68 ± 0.39 m (the paper: 2.64 m, 12.86 m). Trial 5 is the one that consensus
//! loses at both L (L = 0: 2.44 m): at L = 1 vehicle 2's error averages 27.2 m against 3.7 m
//! at L = 0, growing from step ~320 and through the links of steps 360-440 (8.7 → 30 m) to
//! 70-80 m at the end (`--first-trial 5 --trials 1`, the report's series); not traced further. With Metropolis weights the floor does not help (a copy of paper-sim without
//! `consensus_weights`, `-L 1 --trials 4`): 13.8, 14.9, 1.7, 2.5 m (mean 8.23, OSPA 9.97 m)
//! against 7.17 m in the bold row above; with π = ½ a lowered cell drops below T_P after 3
//! fusions, so the grid is gone about as soon as with Δ = 0. On shared-loop the floor makes V1's
//! consensus help (its file has the figures: 13.15 m at L = 1 against 32.27 m at L = 0).
//! A first, throwaway build took the floor as the Δ of (40) for the cells too, raising them to
//! π like landmarks: their covariance became P/π, so they were no longer cells (fused by
//! products, never summed per cell in the estimate). It gave 5.34 m on trials 0-5, 382 ms of
//! fusion per vehicle-step, and in the two-vehicle drive a second component 0.26 m from the
//! landmark, of weight 0.040, extracted as a duplicate (the drive test failed); with the flat
//! rule the drive test passes.
//!
//! The broadcast frame variance (2026-12-24, [`V1Vehicle::broadcast_map`]). With the floor, the
//! trial that consensus lost (trial 5 above) looked like the frame error that paper-sim's
//! `broadcast_frame_variance = 4` cured for DMV-PHD-SLAM, so V1 now takes that variance too
//! (its landmarks widened, the grid cells not). Same command, ε weights:
//!
//! | | L = 0 | L = 1, the floor | L = 1, the floor and the variance (now) |
//! |---|---|---|---|
//! | trials 0-5 | 2.02 | 3.40 | 2.0 2.8 1.5 1.5 1.8 3.0 (2.11, OSPA 7.43 m) |
//! | trials 6-11 | 1.84 | 1.96 | 1.3 2.7 1.2 2.3 1.0 2.9 (1.90, OSPA 7.17 m) |
//! | trials 0-11 | 1.93 m, OSPA 16.01 m | 2.68 m, OSPA 9.14 m | **2.01 m, OSPA 7.30 m** |
//!
//! Against the floor alone: −0.67 ± 0.48 m (lower in 6 of 12; trial 5 8.8 → 3.0 m), OSPA
//! −1.84 ± 0.28 m (12 of 12). Against L = 0: +0.08 ± 0.14 m (lower in 7 of 12, medians 1.92
//! both), no measurable difference, and the OSPA lower by 8.71 ± 0.18 m (12 of 12). The paper:
//! 4.37 → 2.78 m. Fusion 83 ms and local 48 ms per vehicle-step on trials 0-5 (two runs side by
//! side). Sending the MAP particle's map as well (paper-sim's `broadcast_estimate = "map"`,
//! trials 0-5): 2.0 2.3 2.0 3.2 7.0 2.9 m (3.21, OSPA 8.07 m), so V1 keeps its EAP estimate.
//! At L = 2 (trials 0-5, `-L 2 --trials 6`): 3.1 2.3 2.1 1.6 24.0 2.8 m (5.99, OSPA 7.89 m;
//! fusion 144 ms per vehicle-step), against L = 1 +3.88 ± 3.67 m: trial 4 diverges; the other
//! five average 2.39 m against 2.17 m at L = 1 (within 1.1 m trial by trial). The floor alone
//! gave 3.42 m at L = 2; DMV-PHD-SLAM's L = 2 was also worse than its L = 1 (paper-sim's file),
//! with the same ε in each iteration (below: ε per step).
//! Trial 4 (`--first-trial 4 --trials 1`, the report's series, L = 2 against L = 1): vehicle 0
//! has drifted 10-11 m by step 120, before any link, at both L. In the linked steps 120-200 (4-6
//! links per step) vehicle 1's error falls from 2.5 to 0.5 m at L = 1 but rises from 1.5 m at
//! step 140 to 8.3 m at step 200 at L = 2, towards vehicle 0's 8.5-9.7 m: what the second
//! iteration carrying vehicle 0's frame into vehicle 1's would give (not isolated further). With
//! no links after step 200, vehicle 1 stays at 6.7-11.2 m until step 310, then diverges (29 m at
//! step 320, 103 m at 360, 187 m at 680).
//! Widening only the first iteration's message (2026-12-24, a throwaway build: no frame variance
//! on what a vehicle sends after it has fused in that time step) does not cure it; it moves it.
//! Trials 0, 1, 2, 4 at L = 2: 2.83, 22.33, 1.63, 2.47 m (OSPA 12.13, 12.62, 9.89, 11.15 m)
//! against 3.11, 2.28, 2.10, 23.99 m (OSPA 8.65, 7.33, 7.11, 10.18 m). Now trial 1 diverges:
//! vehicle 3 is at 4.0 m at step 100, 14.2 m at step 200 and 117 m at step 300. The OSPA is
//! worse in all four. DMV-PHD-SLAM at L = 2 with the same build is worse as well (paper-sim's
//! file), so every iteration stays widened.
//! Paper-sim's ε per time step (`consensus_weights = { laplacian_per_step = 0.0625 }`, since
//! 2026-12-24: at L = 2 each iteration pulls by 0.03125, so two iterations pull a vehicle
//! towards a neighbour's frame about as far as L = 1's one) does not cure it either; like the
//! widening of the first iteration only, it moves it. Trial 4 at L = 2 (`--first-trial 4
//! --trials 1`): 2.91 m / OSPA 10.06 m against 23.99 / 10.18; trials 0-2 (`-L 2 --trials 3`):
//! 8.21, **21.36**, 2.06 m (OSPA 10.86, 11.17, 8.48 m) against 3.11, 2.28, 2.10 m. So over
//! trials 0-2 and 4, 8.64 m against 7.87 m, with trial 1 now the divergent one. Local 51-97 ms,
//! fusion 230-442 ms per vehicle-step (beside builds and other runs).
//! On shared-loop (its file has the figures) L = 1 gives 8.96 m against 13.15 m with the floor
//! alone and 32.27 m at L = 0 (−23.31 ± 2.46 m, lower in 12 of 12).

use super::estimator::DistributedEstimator;
use super::{BaselineError, Scan};
use crate::config::{EstimateKind, FilterConfig};
use crate::fusion::FlatPrior;
use crate::gaussian::Component;
use crate::gm::{reduce_components, GmMap};
use crate::models::{Control, Measurement, Pose};
use crate::slam::{StepReport, Vehicle};
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The paper's bin side \[m\] (Section VII-A).
pub const PAPER_BIN: f64 = 5.0;
/// The paper's β (Section VII-A), read as the covariance scale of the grid components.
pub const PAPER_BETA: f64 = 1.8;

/// Bad parameters for the V1 grid.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("V1 grid: `{field}` = {value}: {reason}")]
pub struct GridError {
    pub field: &'static str,
    pub value: String,
    pub reason: &'static str,
}

/// The parameters of the flat initial PHD.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridConfig {
    /// Bin side b \[m\] (5 m in the paper).
    pub bin: f64,
    /// β: each component's covariance is `β b²/12 · I` (1.8 in the paper; see the module doc).
    pub beta: f64,
    /// The flat level ρ [landmarks per m²]: each component weighs `ρ b²`.
    pub density: f64,
}

impl GridConfig {
    /// The grid of `cfg.v1_grid` (the paper's b = 5 m, β = 1.8 unless a scenario sets
    /// `[filter.v1_grid]`) at the level of `cfg`'s Δ (a caller that knows the map's density sets
    /// `density` to it).
    #[must_use]
    pub fn of_filter(cfg: &FilterConfig) -> Self {
        Self { bin: cfg.v1_grid.bin, beta: cfg.v1_grid.beta, density: cfg.delta }
    }
}

/// The rectangle the grid covers (the scenario's area).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridArea {
    pub min_x: f64,
    pub max_x: f64,
    pub min_y: f64,
    pub max_y: f64,
}

/// The flat initial map PHD: one component `ρ b² N(m; c_ij, β b²/12 I)` at the centre `c_ij` of
/// every b × b bin of the area, `nx × ny` bins (a partial last bin counts as a bin).
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    min_x: f64,
    min_y: f64,
    bin: f64,
    nx: usize,
    ny: usize,
    weight: f64,
    cov: Matrix2<f64>,
}

impl Grid {
    /// # Errors
    /// [`GridError`] naming the first parameter out of range (non-positive or non-finite bin,
    /// β or density, an empty area, more than 10⁷ bins).
    pub fn new(area: &GridArea, cfg: &GridConfig) -> Result<Self, GridError> {
        let bad = |field, value: f64, reason| Err(GridError { field, value: value.to_string(), reason });
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !pos(cfg.bin) {
            return bad("bin", cfg.bin, "must be positive");
        }
        if !pos(cfg.beta) {
            return bad("beta", cfg.beta, "must be positive");
        }
        if !pos(cfg.density) {
            return bad("density", cfg.density, "must be positive");
        }
        let (w, h) = (area.max_x - area.min_x, area.max_y - area.min_y);
        if !pos(w) || !area.min_x.is_finite() {
            return bad("area.x", w, "must be [min, max] with min < max");
        }
        if !pos(h) || !area.min_y.is_finite() {
            return bad("area.y", h, "must be [min, max] with min < max");
        }
        // 900 / 5 is exactly 180; a side within rounding of a whole number of bins is that number
        let count = |side: f64| {
            let n = side / cfg.bin;
            if (n - n.round()).abs() < 1e-9 * n.max(1.0) {
                n.round()
            } else {
                n.ceil()
            }
        };
        let (nx, ny) = (count(w), count(h));
        if nx * ny > 1e7 {
            return bad("bin", cfg.bin, "gives more than 10^7 grid components");
        }
        Ok(Self {
            min_x: area.min_x,
            min_y: area.min_y,
            bin: cfg.bin,
            nx: nx as usize,
            ny: ny as usize,
            weight: cfg.density * cfg.bin * cfg.bin,
            cov: Matrix2::identity() * (cfg.beta * cfg.bin * cfg.bin / 12.0),
        })
    }

    /// Number of components, `nx · ny`.
    #[must_use]
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bins along x and y.
    #[must_use]
    pub fn dims(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }

    /// The weight `ρ b²` of every component.
    #[must_use]
    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// The covariance `β b²/12 · I` of every component.
    #[must_use]
    pub fn cov(&self) -> Matrix2<f64> {
        self.cov
    }

    /// The area `b²` of one bin.
    #[must_use]
    pub fn cell_area(&self) -> f64 {
        self.bin * self.bin
    }

    /// The grid as the fusion's flat prior: its components are fused as the density of their
    /// cell ([`FlatPrior`]), and where a map holds no component its density is taken as
    /// `prune_threshold / b²`, the densest cell its pruning can have removed ([`FlatPrior::floor`]).
    #[must_use]
    pub fn flat_prior(&self, prune_threshold: f64) -> FlatPrior {
        FlatPrior { cov: self.cov, cell_area: self.cell_area(), floor: prune_threshold / self.cell_area() }
    }

    /// `∫ D₀ = Σ ρ b²`: the expected number of landmarks of the flat prior.
    #[must_use]
    pub fn integral(&self) -> f64 {
        self.weight * self.len() as f64
    }

    /// Component `k` (x-major: `k = i · ny + j` for bin (i, j)), so the grid is sorted by x.
    #[must_use]
    pub fn component(&self, k: usize) -> Component {
        let (i, j) = (k / self.ny, k % self.ny);
        let centre = Vector2::new(self.min_x + (i as f64 + 0.5) * self.bin, self.min_y + (j as f64 + 0.5) * self.bin);
        Component { weight: self.weight, mean: centre, cov: self.cov }
    }

    /// Every component, in index order.
    #[must_use]
    pub fn components(&self) -> Vec<Component> {
        (0..self.len()).map(|k| self.component(k)).collect()
    }

    /// The index of the grid component `c` is bit for bit, if it is one (an untouched prior
    /// component: never corrected nor fused).
    #[must_use]
    pub fn untouched_index(&self, c: &Component) -> Option<usize> {
        if c.weight != self.weight {
            return None;
        }
        self.cell_index(c)
    }

    /// The index of the cell `c` stands for, if it is a grid component of any weight: the
    /// grid's covariance and a bin centre, bit for bit (untouched, missed by a correction, which
    /// only scales it, or fused against the floor, [`FlatPrior::fused_cell`]).
    #[must_use]
    pub fn cell_index(&self, c: &Component) -> Option<usize> {
        if c.cov != self.cov {
            return None;
        }
        let fi = ((c.mean.x - self.min_x) / self.bin).floor();
        let fj = ((c.mean.y - self.min_y) / self.bin).floor();
        if !(fi >= 0.0 && fj >= 0.0 && fi < self.nx as f64 && fj < self.ny as f64) {
            return None;
        }
        let k = fi as usize * self.ny + fj as usize;
        (self.component(k).mean == c.mean).then_some(k)
    }

    /// The PHD of the grid alone at `m`, summed over the components within `radius` of `m`.
    #[must_use]
    pub fn density_at(&self, m: &Vector2<f64>, radius: f64) -> f64 {
        (0..self.len()).map(|k| self.component(k)).filter(|c| (c.mean - m).norm() <= radius).map(|c| c.eval(m)).sum()
    }
}

/// The filter configuration of V1 for a scenario's DMV-PHD-SLAM configuration: Δ = 0, the grid
/// as the fusion's flat prior with the floor of the scenario's `T_P` ([`Grid::flat_prior`]), a
/// component cap raised by the grid size, and no `broadcast_estimate` of its own: V1 sends its
/// estimate of the `estimate` kind (paper-sim's MAP map gave 3.21 m against 2.11 m with the
/// EAP, "The broadcast frame variance" in the module doc). Everything else is DMV-PHD-SLAM's,
/// the broadcast frame variance included ([`Vehicle::broadcast_of`] widens only the
/// landmarks).
#[must_use]
pub fn v1_filter_config(dmv: &FilterConfig, grid: &Grid) -> FilterConfig {
    let mut cfg = dmv.clone();
    cfg.delta = 0.0;
    cfg.broadcast_estimate = None;
    cfg.fusion_flat_prior = Some(grid.flat_prior(dmv.reducer.prune_threshold));
    cfg.reducer.max_components = dmv.reducer.max_components.saturating_add(grid.len());
    cfg
}

/// One vehicle's DMV-PHD-SLAM-V1 estimator.
#[derive(Clone, Debug)]
pub struct V1Vehicle {
    inner: Vehicle,
    grid: Arc<Grid>,
}

impl V1Vehicle {
    /// A V1 vehicle at the known `initial_pose`, every particle holding the flat grid prior.
    /// `dmv` is the scenario's DMV-PHD-SLAM configuration (see [`v1_filter_config`]).
    #[must_use]
    pub fn new(id: usize, dmv: &FilterConfig, grid: Arc<Grid>, initial_pose: Pose, seed: u64) -> Self {
        let cfg = v1_filter_config(dmv, &grid);
        let inner = Vehicle::with_initial_map(id, cfg, initial_pose, seed, grid.components());
        Self { inner, grid }
    }

    /// The underlying particle filter.
    #[must_use]
    pub fn vehicle(&self) -> &Vehicle {
        &self.inner
    }

    #[must_use]
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The scan at the known initial pose ([`Vehicle::observe_initial`]).
    pub fn observe_initial(&mut self, zs: &[Measurement]) {
        self.inner.observe_initial(zs);
    }

    /// The unconditional map PHD `D̂`: MAP (12) as [`Vehicle::map_estimate`]; EAP (9) with the
    /// grid components of all particles ([`Grid::cell_index`]) summed per cell before the
    /// reducer (they are one Gaussian per cell, so the sum is exact).
    #[must_use]
    pub fn map_estimate(&self) -> GmMap {
        let cfg = self.inner.config();
        if cfg.estimate == EstimateKind::Map {
            return self.inner.map_estimate();
        }
        let particles = self.inner.particles();
        let weights = self.inner.weights();
        let mut cell = vec![0.0; self.grid.len()];
        let mut rest: Vec<Component> = Vec::new();
        let mut i = 0;
        while i < particles.len() {
            // resampled copies share one map (consecutive), as in `Vehicle::map_estimate`
            let map = &particles[i].map;
            let mut w = 0.0;
            while i < particles.len() && Arc::ptr_eq(&particles[i].map, map) {
                w += weights[i];
                i += 1;
            }
            for c in map.iter() {
                match self.grid.cell_index(c) {
                    Some(k) => cell[k] += c.weight * w,
                    None => rest.push(Component { weight: c.weight * w, ..*c }),
                }
            }
        }
        let mut all: Vec<Component> = cell
            .iter()
            .enumerate()
            .filter(|(_, w)| **w > 0.0)
            .map(|(k, &w)| Component { weight: w, ..self.grid.component(k) })
            .collect();
        all.append(&mut rest);
        reduce_components(&mut all, &cfg.reducer);
        GmMap { components: all, delta: cfg.delta, viewpoint: None }
    }

    /// What V1 broadcasts: its estimate `D̂` ([`Self::map_estimate`]) as
    /// [`Vehicle::broadcast_of`] sends it: its landmarks widened by the broadcast frame variance,
    /// its grid cells (the configuration's flat prior) as they are.
    #[must_use]
    pub fn broadcast_map(&self) -> GmMap {
        self.inner.broadcast_of(self.map_estimate())
    }

    /// Grid components still untouched in the MAP particle's map (a diagnostic: the part of the
    /// area this vehicle has neither seen nor learnt about by fusion).
    #[must_use]
    pub fn untouched_grid(&self) -> usize {
        let best = &self.inner.particles()[self.inner.best_particle()].map;
        best.iter().filter(|c| self.grid.untouched_index(c).is_some()).count()
    }
}

impl DistributedEstimator for V1Vehicle {
    type Message = GmMap;

    fn id(&self) -> usize {
        self.inner.id()
    }

    fn broadcast(&self) -> GmMap {
        self.broadcast_map()
    }

    fn unheard(&self) -> GmMap {
        GmMap::new(self.inner.config().delta)
    }

    fn message_len(message: &GmMap) -> usize {
        message.len()
    }

    fn fuse(&mut self, own_weight: f64, neighbours: &[(f64, &GmMap)]) {
        self.inner.fuse(own_weight, neighbours);
    }

    fn local_step(&mut self, control: &Control, scan: &Scan<'_>) -> Result<StepReport, BaselineError> {
        Ok(self.inner.step(control, scan.measurements()))
    }

    fn pose_estimate(&self) -> Pose {
        self.inner.pose_estimate()
    }

    fn landmarks(&self) -> Vec<Vector2<f64>> {
        self.inner.landmarks()
    }
}

#[cfg(test)]
#[path = "v1_tests.rs"]
mod tests;
