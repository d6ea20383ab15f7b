//! The `explorer-server baseline` command: figures in JSON, and one-line errors with exit
//! status 2 for bad flags.

use std::process::Command;

fn baseline(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_explorer-server"))
        .arg("baseline")
        .args(args)
        .output()
        .expect("the binary runs")
}

#[test]
fn json_report_has_every_figure() {
    let out = baseline(&[
        "--policy",
        "oracle",
        "--level",
        "0",
        "--episodes",
        "20",
        "--seed",
        "3",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(v["episodes"], 20);
    assert_eq!(v["policy"], "oracle");
    assert_eq!(v["rules"], "paper");
    assert_eq!(v["collision_sampling"], "discrete");
    let counts = ["destroyed", "located", "timeout"].map(|k| v[k].as_u64().unwrap());
    assert_eq!(
        counts.iter().sum::<u64>(),
        20,
        "exactly one outcome per episode"
    );
    for k in [
        "win_rate",
        "mission_completion",
        "mean_mar",
        "mean_bha",
        "mean_length",
        "steps_per_second",
    ] {
        assert!(v[k].as_f64().unwrap().is_finite(), "{k}");
    }
    // The oracle pursues the truth: it wins every one of these.
    assert_eq!(v["win_rate"], 100.0);
}

#[test]
fn same_seed_same_figures_whatever_the_thread_count() {
    let run = |threads: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_explorer-server"))
            .env("RAYON_NUM_THREADS", threads)
            .args([
                "baseline",
                "--episodes",
                "40",
                "--seed",
                "9",
                "--level",
                "1",
                "--json",
            ])
            .output()
            .unwrap();
        let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        for k in ["steps_per_second", "seconds", "threads"] {
            v.as_object_mut().unwrap().remove(k);
        }
        v
    };
    assert_eq!(run("1"), run("2"));
}

#[test]
fn bad_flags_are_one_line_and_exit_2() {
    for args in [
        &["--policy", "greedy"][..],
        &["--level", "7"],
        &["--rules", "arcade"],
        &["--episodes", "0"],
        &["--episodes", "many"],
        &["--no-such-flag"],
    ] {
        let out = baseline(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("explorer-server: "), "{err}");
        assert!(out.stdout.is_empty());
    }
    let err = String::from_utf8_lossy(&baseline(&["--level", "7"]).stderr).to_string();
    assert!(
        err.contains("--level") && err.contains("allowed 0, 1, 2 or 3"),
        "{err}"
    );
}
