//! The README's examples, run as written (addresses and output files aside).

use super::{root, text};

/// The lines of the first fenced block after `heading` in the README.
fn block_after(heading: &str) -> Vec<String> {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let from = readme
        .find(heading)
        .unwrap_or_else(|| panic!("the README has `{heading}`"));
    readme[from..]
        .lines()
        .skip_while(|l| !l.starts_with("```"))
        .skip(1)
        .take_while(|l| !l.starts_with("```"))
        .map(str::to_string)
        .collect()
}

/// "Walking Digit": the mock with realistic dynamics, then `deploy` to the goal, real time.
#[test]
fn walking_digit_runs_as_written() {
    let lines = block_after("### Walking Digit");
    assert_eq!(lines.len(), 2, "{lines:#?}");
    let args = |line: &str| -> Vec<String> {
        let rest = line
            .strip_prefix("cargo run --release -- ")
            .unwrap_or_else(|| panic!("`{line}` runs the binary"));
        rest.trim_end_matches('&')
            .split_whitespace()
            .map(str::to_string)
            .collect()
    };
    let tmp = tempfile::tempdir().unwrap();
    // The mock, on a free port instead of the README's 8080.
    let mut mock_args = args(&lines[0]);
    assert_eq!(mock_args[0], "mock-robot");
    let listen = mock_args.iter().position(|a| a == "--listen").unwrap() + 1;
    assert_eq!(mock_args[listen], "127.0.0.1:8080");
    mock_args[listen] = "127.0.0.1:0".into();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_digit-planner"))
        .args(&mock_args)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().unwrap()),
        &mut line,
    )
    .unwrap();
    let _mock = super::foxglove::Kill(child);
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap()
        .to_string();
    let mut deploy_args = args(&lines[1]);
    assert_eq!(deploy_args[0], "deploy");
    for a in &mut deploy_args {
        if a == "ws://127.0.0.1:8080" {
            *a = format!("ws://{addr}");
        } else if a == "frames.jsonl" {
            *a = tmp.path().join("frames.jsonl").display().to_string();
        }
    }
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_digit-planner"))
        .args(&deploy_args)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("at the goal: the robot reports"),
        "{}",
        text(&o)
    );
    assert!(tmp.path().join("frames.jsonl").exists());
}

/// The config example: every key it shows holds the value it shows, as `config` prints it and
/// as a file holding just that block reads.
#[test]
fn the_config_example_is_the_default_config() {
    let lines = block_after("`digit-planner config` prints every key");
    let example = lines.join("\n");
    let cfg = pipeline::Config::from_toml(&example).unwrap_or_else(|e| panic!("{e}"));
    let default = serde_json::to_value(pipeline::Config::default()).unwrap();
    let shown = serde_json::to_value(&cfg).unwrap();
    assert_eq!(shown, default, "the README's values are the defaults");
    let o = super::run(&root(), &["config"]);
    assert!(o.status.success(), "{}", text(&o));
    let printed = String::from_utf8_lossy(&o.stdout);
    let mut section = String::new();
    for l in &lines {
        let t = l.split('#').next().unwrap().trim();
        if t.starts_with('[') {
            section = t.to_string();
            assert!(printed.contains(&section), "`config` prints {section}");
        } else if let Some((k, v)) = t.split_once(" = ") {
            // Arrays are printed one item a line; their values are checked above.
            let want = if v.starts_with('[') {
                format!("{k} = [")
            } else {
                format!("{k} = {v}")
            };
            let from = printed.find(&section).unwrap_or(0);
            assert!(
                printed[from..].lines().any(|p| p.trim() == want),
                "`config` prints `{want}` in {section:?}"
            );
        }
    }
}
