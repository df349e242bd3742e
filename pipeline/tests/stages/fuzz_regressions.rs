//! Every input a fuzzer kept (`pipeline/fuzz/regressions/TARGET/` and
//! `digit_bridge/fuzz/regressions/TARGET/`) through its target's entry point, in CI: what the
//! fuzzers found stays fixed. Each target has its folder, and each folder a target.

#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::time::{Duration, Instant};

fn replay(dir: &Path, targets: &[(&str, pipeline::fuzz::Target)]) -> usize {
    let mut folders: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    folders.sort();
    let mut names: Vec<String> = targets.iter().map(|(n, _)| n.to_string()).collect();
    names.sort();
    assert_eq!(folders, names, "{}: one folder per target", dir.display());
    let mut n = 0;
    for (name, target) in targets {
        for e in std::fs::read_dir(dir.join(name)).unwrap() {
            let path = e.unwrap().path();
            if path.file_name().is_some_and(|f| f == ".keep") {
                continue;
            }
            let bytes = std::fs::read(&path).unwrap();
            let t = Instant::now();
            let run = std::panic::catch_unwind(|| target(&bytes));
            assert!(run.is_ok(), "{name}: {} panics again", path.display());
            assert!(
                t.elapsed() < Duration::from_secs(20),
                "{name}: {} took {:?}",
                path.display(),
                t.elapsed()
            );
            n += 1;
        }
    }
    n
}

#[test]
fn inputs_the_fuzzers_found_stay_fixed() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let a = replay(
        &root.join("pipeline/fuzz/regressions"),
        pipeline::fuzz::TARGETS,
    );
    let b = replay(
        &root.join("digit_bridge/fuzz/regressions"),
        digit_bridge::fuzz::TARGETS,
    );
    eprintln!("{a} pipeline and {b} digit_bridge fuzz regressions replayed");
}
