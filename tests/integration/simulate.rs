use super::{root, run, text};

#[test]
fn committed_recordings_are_reproducible() {
    let tmp = tempfile::tempdir().unwrap();
    let mut total = 0;
    for name in ["lab_room", "paper_single", "paper_three"] {
        let scene = root().join(format!("recordings/scenes/{name}.toml"));
        let out = tmp.path().join(format!("{name}.mcap"));
        let o = run(
            tmp.path(),
            &[
                "simulate",
                scene.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
        );
        assert!(o.status.success(), "{}", text(&o));
        let fresh = std::fs::read(&out).unwrap();
        let committed = std::fs::read(root().join(format!("recordings/{name}.mcap"))).unwrap();
        assert!(
            fresh == committed,
            "recordings/{name}.mcap is stale: run `bash recordings/regenerate.sh`"
        );
        for ext in ["yaml", "pgm"] {
            let fresh = std::fs::read(tmp.path().join(format!("{name}_gt.{ext}"))).unwrap();
            let committed =
                std::fs::read(root().join(format!("recordings/{name}_gt.{ext}"))).unwrap();
            assert!(fresh == committed, "recordings/{name}_gt.{ext} is stale");
        }
        assert!(fresh.len() <= 5_000_000, "{name}: {} bytes", fresh.len());
        total += fresh.len();
    }
    assert!(total <= 15_000_000, "recordings total {total} bytes");
}

#[test]
fn bad_scene_is_a_clear_error_with_exit_1() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"x\"\nseed = 1\n[room]\nmin = [0, 0]\nmax = [1, 1]\nwalls = 3\n",
    )
    .unwrap();
    let o = run(
        tmp.path(),
        &["simulate", bad.to_str().unwrap(), "--out", "x.mcap"],
    );
    assert_eq!(o.status.code(), Some(1));
    let t = text(&o);
    assert!(
        t.contains("bad.toml") && t.contains("walls") && t.contains("line 6"),
        "{t}"
    );
    let o = run(tmp.path(), &["simulate", "missing.toml", "--out", "x.mcap"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("missing.toml"));
}

#[test]
fn help_names_every_working_subcommand() {
    let o = run(&root(), &["--help"]);
    assert!(o.status.success());
    assert!(
        text(&o).contains("simulate")
            && text(&o).contains("deploy")
            && text(&o).contains("mock-robot")
            && text(&o).contains("plan")
            && text(&o).contains("replay")
            && text(&o).contains("info")
    );
    let o = run(&root(), &["simulate", "--help"]);
    assert!(o.status.success() && text(&o).contains("--out"));
}
