//! What a run leaves in `--out`: files moved into place only at the end, nothing of an earlier
//! run taken for this one's, one report shape in every branch, config checked before any work.

use std::collections::BTreeSet;
use std::path::Path;

use pipeline::grid::{Cell, OccupancyGrid};

use super::{root, run, text};

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

/// The key paths of a JSON value two levels deep (`plan`, `plan.status`, ...).
fn key_paths(v: &serde_json::Value) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    if let serde_json::Value::Object(m) = v {
        for (k, x) in m {
            out.insert(k.clone());
            if let serde_json::Value::Object(inner) = x {
                out.extend(inner.keys().map(|j| format!("{k}.{j}")));
            }
        }
    }
    out
}

/// A map with a wall across it (no way from the west half to the east) and a free one.
fn write_maps(dir: &Path) {
    let mut g = OccupancyGrid::new([0.0, 0.0], 0.05, 80, 40, Cell::Free);
    for r in 0..40 {
        g.set(40, r, Cell::Occupied);
    }
    pipeline::grid::write_map(&g, &dir.join("walled.yaml")).unwrap();
    let g = OccupancyGrid::new([0.0, 0.0], 0.05, 80, 40, Cell::Free);
    pipeline::grid::write_map(&g, &dir.join("open.yaml")).unwrap();
}

fn plan(dir: &Path, map: &str, out: &str) -> std::process::Output {
    let args = [
        "plan", "--map", map, "--start", "0.6,1", "--goal", "3.4,1", "--out", out, "--stamp", "1",
    ];
    run(dir, &args)
}

#[test]
fn a_failing_run_leaves_the_earlier_runs_files_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = root().join("recordings/paper_single.mcap");
    let o = run(tmp.path(), &["replay", rec.to_str().unwrap(), "--out", "d"]);
    assert!(o.status.success(), "{}", text(&o));
    let before: Vec<(String, Vec<u8>)> = std::fs::read_dir(tmp.path().join("d"))
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    assert!(
        before.len() >= 7,
        "{:?}",
        before.iter().map(|b| &b.0).collect::<Vec<_>>()
    );
    // A second run fails part-way (a file that is not MCAP), a third on a bad config value.
    std::fs::write(tmp.path().join("bad.mcap"), b"not an mcap file at all").unwrap();
    let o = run(tmp.path(), &["replay", "bad.mcap", "--out", "d"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    std::fs::write(tmp.path().join("c.toml"), "inflation_m = -0.1\n").unwrap();
    let o = run(
        tmp.path(),
        &[
            "replay",
            rec.to_str().unwrap(),
            "--config",
            "c.toml",
            "--out",
            "d",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("`inflation_m`"), "{}", text(&o));
    for (name, bytes) in &before {
        assert_eq!(
            &std::fs::read(tmp.path().join("d").join(name)).unwrap(),
            bytes,
            "{name} changed"
        );
    }
    // No staging folder is left behind.
    let left: Vec<String> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    // The report names the run the files are from.
    let r = read_json(&tmp.path().join("d/report.json"));
    assert_eq!(r["input"]["name"], rec.to_str().unwrap());
    assert_eq!(r["input"]["sha256"].as_str().unwrap().len(), 64);
}

#[test]
fn a_run_without_a_path_removes_the_earlier_path() {
    let tmp = tempfile::tempdir().unwrap();
    write_maps(tmp.path());
    let o = plan(tmp.path(), "open.yaml", "d");
    assert!(o.status.success(), "{}", text(&o));
    assert!(tmp.path().join("d/path.json").is_file());
    let o = plan(tmp.path(), "walled.yaml", "d");
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        !tmp.path().join("d/path.json").exists(),
        "a stale path.json"
    );
    let r = read_json(&tmp.path().join("d/report.json"));
    assert_eq!(r["plan"]["status"], "no_path");
    assert!(
        r["plan"]["reason"]
            .as_str()
            .unwrap()
            .contains("traversable space"),
        "{}",
        r["plan"]
    );
    assert_eq!(r["input"]["name"], "walled.yaml");
}

/// Solved, no path and no query: the same keys, `null` where a branch has no value.
#[test]
fn the_report_has_every_key_in_every_branch() {
    let tmp = tempfile::tempdir().unwrap();
    write_maps(tmp.path());
    assert!(plan(tmp.path(), "open.yaml", "solved").status.success());
    assert_eq!(
        plan(tmp.path(), "walled.yaml", "none").status.code(),
        Some(2)
    );
    let bytes = std::fs::read(root().join("recordings/paper_single.mcap")).unwrap();
    std::fs::write(tmp.path().join("cut.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    let o = run(
        tmp.path(),
        &["replay", "cut.mcap", "--out", "asked_nothing"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let o = run(
        tmp.path(),
        &[
            "replay",
            root()
                .join("recordings/paper_single.mcap")
                .to_str()
                .unwrap(),
            "--out",
            "rec",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let keys = |d: &str| key_paths(&read_json(&tmp.path().join(d).join("report.json")));
    let (solved, none) = (keys("solved"), keys("none"));
    let (nothing, rec) = (keys("asked_nothing"), keys("rec"));
    assert_eq!(solved, none, "solved vs no path");
    assert_eq!(rec, nothing, "solved vs no query");
    // A recording's report holds what a map's does, and perception's figures besides.
    assert!(
        solved.is_subset(&rec),
        "{:?}",
        solved.difference(&rec).collect::<Vec<_>>()
    );
    assert!(rec.contains("perception.clouds") && rec.contains("plan.stats"));
    let r = read_json(&tmp.path().join("asked_nothing/report.json"));
    assert_eq!(r["plan"]["status"], "not_asked");
    assert!(r["plan"]["stats"].is_null());
    let r = read_json(&tmp.path().join("solved/report.json"));
    assert!(r["perception"].is_null(), "a map has no perception figures");
    assert_eq!(r["config"]["inflation_m"], 0.4, "the resolved config");
    assert_eq!(r["version"], env!("CARGO_PKG_VERSION"));
}

#[test]
fn config_prints_the_defaults_and_bad_values_stop_before_any_output() {
    let tmp = tempfile::tempdir().unwrap();
    let o = run(tmp.path(), &["config"]);
    assert!(o.status.success(), "{}", text(&o));
    let text_default = String::from_utf8(o.stdout).unwrap();
    assert!(text_default.contains("# metres per cell"), "{text_default}");
    let back = pipeline::Config::from_toml(&text_default).unwrap();
    assert_eq!(back.plan.k1, pipeline::Config::default().plan.k1);
    let o = run(tmp.path(), &["config", "--preset", "paper"]);
    let paper = pipeline::Config::from_toml(&String::from_utf8(o.stdout).unwrap()).unwrap();
    assert_eq!(
        (paper.plan.k0, paper.plan.k1, paper.plan.guide_bias),
        (4.0, 2.0, 0.0)
    );
    write_maps(tmp.path());
    for (body, key) in [
        ("[grid]\nband_m = [1.8, 0.05]\n", "grid.band_m"),
        ("inflation_m = nan\n", "inflation_m"),
        ("[barrier]\ndegree = 12\n", "barrier.degree"),
        ("[plan]\nsteps = 0\n", "plan.steps"),
    ] {
        std::fs::write(tmp.path().join("c.toml"), body).unwrap();
        let o = run(
            tmp.path(),
            &[
                "plan",
                "--map",
                "open.yaml",
                "--start",
                "0.6,1",
                "--goal",
                "3.4,1",
                "--config",
                "c.toml",
                "--out",
                "o",
            ],
        );
        assert_eq!(o.status.code(), Some(1), "{body}: {}", text(&o));
        assert!(
            text(&o).contains(&format!("`{key}`")),
            "{body}: {}",
            text(&o)
        );
        assert!(!tmp.path().join("o").exists(), "{body}: wrote outputs");
    }
    // A flag is checked with the file: a zero time budget names its key.
    let o = run(
        tmp.path(),
        &[
            "plan",
            "--map",
            "open.yaml",
            "--start",
            "0.6,1",
            "--goal",
            "3.4,1",
            "--time-budget-ms",
            "0",
            "--out",
            "o",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("`plan.time_budget_ms`"), "{}", text(&o));
    // A map file with thresholds out of order is refused.
    std::fs::write(
        tmp.path().join("t.yaml"),
        "image: open.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.2\nfree_thresh: 0.6\n",
    )
    .unwrap();
    let o = run(
        tmp.path(),
        &[
            "plan", "--map", "t.yaml", "--start", "0.6,1", "--goal", "3.4,1", "--out", "o",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("free_thresh"), "{}", text(&o));
}

/// Errors are said once, and logs redirected to a file carry no colour codes.
#[test]
fn errors_are_said_once_and_redirected_logs_have_no_colour() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir(tmp.path().join("dir.mcap")).unwrap();
    let o = run(tmp.path(), &["replay", "dir.mcap", "--out", "o"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.matches("os error").count(), 1, "{err}");
    assert!(err.contains("dir.mcap"), "{err}");
    let rec = root().join("recordings/paper_single.mcap");
    let o = run(
        tmp.path(),
        &["-v", "replay", rec.to_str().unwrap(), "--out", "o"],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(!o.stderr.is_empty(), "info logs at -v");
    assert!(
        !o.stderr.contains(&0x1b),
        "escape codes in redirected stderr"
    );
}
