//! Topology scripts: each feature against hand-worked adjacency, and each error kind.

use crate::topology::{Mode, Topology, TopologyError};

fn topo(text: &str) -> Topology {
    Topology::parse(text, "topo.toml").unwrap()
}

fn expect_err(text: &str, line: usize, field: &str) -> TopologyError {
    let e = Topology::parse(text, "bad-topo.toml").expect_err("malformed script must not parse");
    let msg = e.to_string();
    assert!(msg.contains(&format!("bad-topo.toml:{line}:")), "wrong file/line in: {msg}");
    assert!(msg.contains(field), "field `{field}` missing in: {msg}");
    assert_eq!(e.line(), Some(line), "{msg}");
    e
}

const ALL: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

#[test]
fn no_rules_passes_the_distance_edges_through_normalised() {
    let t = topo("vehicles = 4\n");
    assert_eq!(t.edges(5, &[(2, 1), (0, 3), (1, 2), (3, 3)], 4), vec![(0, 3), (1, 2)]);
    // ids beyond n_vehicles are dropped
    assert_eq!(t.edges(5, &[(0, 1), (1, 5)], 4), vec![(0, 1)]);
    assert!(t.check_vehicles(4).is_ok());
    let e = t.check_vehicles(3).unwrap_err().to_string();
    assert!(e.contains("topo.toml:1:") && e.contains("vehicles"), "{e}");
}

#[test]
fn windows_replace_add_remove_inclusive_bounds() {
    let t = topo(
        "vehicles = 4
[[window]]
from = 10
to = 20
edges = [[0, 1], [2, 1]]
[[window]]
from = 15
to = 15
mode = \"add\"
edges = [[0, 3]]
[[window]]
from = 30
to = 40
mode = \"remove\"
edges = [[0, 1]]
",
    );
    assert_eq!(t.windows[0].mode, Mode::Replace);
    let dist = [(0, 1), (2, 3)];
    assert_eq!(t.edges(9, &dist, 4), vec![(0, 1), (2, 3)]);
    assert_eq!(t.edges(10, &dist, 4), vec![(0, 1), (1, 2)]);
    assert_eq!(t.edges(15, &dist, 4), vec![(0, 1), (0, 3), (1, 2)]);
    assert_eq!(t.edges(20, &dist, 4), vec![(0, 1), (1, 2)]);
    assert_eq!(t.edges(21, &dist, 4), vec![(0, 1), (2, 3)]);
    assert_eq!(t.edges(35, &dist, 4), vec![(2, 3)]);
    // replace with an empty list is a blackout
    let t = topo("vehicles = 3\n[[window]]\nfrom = 0\nto = 5\nedges = []\n");
    assert!(t.edges(3, &[(0, 1), (1, 2)], 3).is_empty());
}

#[test]
fn partitions_cut_links_across_groups() {
    let t = topo(
        "vehicles = 5
[partitions]
west = [0, 1]
east = [2, 3]
[[window]]
from = 100
to = 200
partition = [\"west\", \"east\"]
",
    );
    assert_eq!(t.partitions[0].0, "east");
    let all5: Vec<(usize, usize)> = (0..5).flat_map(|a| (a + 1..5).map(move |b| (a, b))).collect();
    assert_eq!(t.edges(99, &all5, 5).len(), 10);
    // vehicle 4 is in no listed group: it keeps no links to the groups
    assert_eq!(t.edges(150, &all5, 5), vec![(0, 1), (2, 3)]);
    // a partition also applies to the edges of the same window
    let t = topo(
        "vehicles = 4
[partitions]
a = [0]
[[window]]
from = 0
to = 9
mode = \"add\"
edges = [[0, 1], [1, 2]]
partition = [\"a\"]
",
    );
    assert_eq!(t.edges(0, &[], 4), vec![(1, 2)]);
}

#[test]
fn events_force_links_from_their_step_on() {
    let t = topo(
        "vehicles = 4
[[event]]
at = 150
up = [[0, 3]]
down = [[1, 2]]
[[event]]
at = 100
down = [[0, 3]]
[[event]]
at = 300
clear = [[1, 2]]
[[window]]
from = 0
to = 1000
edges = [[1, 2]]
",
    );
    // sorted by `at`
    assert_eq!(t.events.iter().map(|e| e.at).collect::<Vec<_>>(), vec![100, 150, 300]);
    assert_eq!(t.edges(99, &[(0, 3)], 4), vec![(1, 2)]);
    assert_eq!(t.edges(100, &[(0, 3)], 4), vec![(1, 2)]);
    assert_eq!(t.edges(150, &[], 4), vec![(0, 3)]);
    assert_eq!(t.edges(299, &[], 4), vec![(0, 3)]);
    // cleared: the window's rule is back
    assert_eq!(t.edges(300, &[], 4), vec![(0, 3), (1, 2)]);
}

#[test]
fn drops_are_seeded_per_link_and_step_and_order_independent() {
    let t = topo("vehicles = 4\n[drop]\nprobability = 0.3\nseed = 7\n");
    let steps = 4000;
    let mut kept = 0;
    let forward: Vec<Vec<(usize, usize)>> = (0..steps).map(|s| t.edges(s, &ALL, 4)).collect();
    for e in &forward {
        kept += e.len();
    }
    // binomial: 24000 trials, σ of the drop rate ≈ 0.003
    let rate = 1.0 - kept as f64 / (6 * steps) as f64;
    assert!((rate - 0.3).abs() < 0.015, "drop rate {rate}");
    // calling backwards, with a subset of the input, or from a clone gives the same answer
    let t2 = t.clone();
    for s in (0..steps).rev().step_by(7) {
        assert_eq!(t2.edges(s, &ALL, 4), forward[s]);
        let only: Vec<_> = forward[s].iter().copied().filter(|l| *l != (0, 1)).collect();
        assert_eq!(t2.edges(s, &[(0, 2), (0, 3), (1, 2), (1, 3), (2, 3)], 4), only);
    }
    // another seed gives another pattern; p = 0 and p = 1 are exact
    let t3 = topo("vehicles = 4\n[drop]\nprobability = 0.3\nseed = 8\n");
    assert!((0..200).any(|s| t3.edges(s, &ALL, 4) != forward[s]));
    assert_eq!(topo("vehicles = 4\n[drop]\nprobability = 0.0\nseed = 1\n").edges(3, &ALL, 4).len(), 6);
    assert!(topo("vehicles = 4\n[drop]\nprobability = 1.0\nseed = 1\n").edges(3, &ALL, 4).is_empty());
    // a drop window
    let t4 = topo("vehicles = 4\n[drop]\nprobability = 1.0\nseed = 1\nfrom = 10\nto = 20\n");
    assert_eq!(t4.edges(9, &ALL, 4).len(), 6);
    assert!(t4.edges(10, &ALL, 4).is_empty() && t4.edges(20, &ALL, 4).is_empty());
    assert_eq!(t4.edges(21, &ALL, 4).len(), 6);
}

#[test]
fn load_reads_files_and_reports_missing_ones() {
    let path = std::env::temp_dir().join(format!("dmv-topo-{}.toml", std::process::id()));
    std::fs::write(&path, "vehicles = 2\n[[window]]\nfrom = 0\nto = 0\nedges = [[0, 1]]\n").unwrap();
    let t = Topology::load(path.to_str().unwrap()).unwrap();
    assert_eq!(t.edges(0, &[], 2), vec![(0, 1)]);
    assert!(t.source.contains("edges"));
    std::fs::write(&path, "vehicles = 2\n[[window]]\nfrom = 0\nto = 0\nedges = [[0, 2]]\n").unwrap();
    let msg = Topology::load(path.to_str().unwrap()).unwrap_err().to_string();
    assert!(msg.contains(&format!("{}:5:", path.display())) && msg.contains("window[0].edges[0]"), "{msg}");
    std::fs::remove_file(&path).unwrap();
    let e = Topology::load("/nonexistent/topo.toml").unwrap_err();
    assert!(matches!(e, TopologyError::Io { .. }) && e.to_string().contains("/nonexistent/topo.toml"));
}

#[test]
fn vehicle_id_out_of_range() {
    let e =
        expect_err("vehicles = 3\n[[window]]\nfrom = 0\nto = 1\nedges = [[0, 1], [1, 3]]\n", 5, "window[0].edges[1]");
    assert!(e.to_string().contains("out of range"));
    expect_err("vehicles = 3\n[[event]]\nat = 4\nup = [[0, 7]]\n", 4, "event[0].up[0]");
    expect_err("vehicles = 3\n[partitions]\nwest = [0, 5]\n", 3, "partitions.west[1]");
    expect_err("vehicles = 3\n[[event]]\nat = 4\ndown = [[1, 1]]\n", 4, "event[0].down[0]");
}

#[test]
fn unknown_partition_name() {
    let e = expect_err(
        "vehicles = 4\n[partitions]\nwest = [0, 1]\n[[window]]\nfrom = 0\nto = 9\npartition = [\"west\", \"est\"]\n",
        7,
        "window[0].partition[1]",
    );
    assert!(e.to_string().contains("`est`") && e.to_string().contains("west"));
    expect_err("vehicles = 4\n[partitions]\na = [0, 1]\nb = [1, 2]\n", 4, "partitions.b");
}

#[test]
fn window_from_after_to() {
    let e = expect_err("vehicles = 4\n\n[[window]]\nfrom = 200\nto = 100\n", 4, "window[0].from");
    assert!(e.to_string().contains("200") && e.to_string().contains("100"));
}

#[test]
fn probability_outside_unit_interval() {
    expect_err("vehicles = 4\n[drop]\nprobability = 1.5\nseed = 7\n", 3, "drop.probability");
    expect_err("vehicles = 4\n[drop]\nprobability = -0.1\nseed = 7\n", 3, "drop.probability");
    expect_err("vehicles = 4\ndrop = { probability = nan, seed = 7 }\n", 2, "drop.probability");
}

#[test]
fn syntax_type_and_unknown_key_errors() {
    let e = expect_err("vehicles = 4\n[[window]\nfrom = 1\n", 2, "near `window`");
    assert!(matches!(e, TopologyError::Syntax { .. }));
    expect_err("vehicles = 4\n[[window]]\nfrom = 1\nto = 2\nmode = \"swap\"\n", 5, "window[0].mode");
    expect_err("vehicles = 4\n[[window]]\nfrom = \"one\"\nto = 2\n", 3, "window[0].from");
    expect_err("vehicles = 4\n[[event]]\nat = 1\nsideways = [[0, 1]]\n", 4, "sideways");
    expect_err("vehicles = 4\n[[window]]\nto = 2\n", 2, "window[0].from");
    expect_err("[[window]]\nfrom = 0\nto = 2\n", 1, "vehicles");
    expect_err("vehicles = 0\n", 1, "vehicles");
    expect_err("vehicles = 4\n[[event]]\nat = 1\nup = [[0, 1]]\ndown = [[1, 0]]\n", 2, "event[0]");
}

#[test]
fn the_documented_format_example_parses() {
    let text = crate::scenario_tests::doc_example(include_str!("topology.rs"));
    let t = Topology::parse(&text, "doc-example.toml").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((t.vehicles, t.windows.len(), t.events.len()), (4, 1, 1));
    assert!(t.drop.is_some());
}
