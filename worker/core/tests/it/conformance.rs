//! The native environments against the committed gymnasium traces (`worker/testdata/traces/`), and the
//! conformance check itself against perturbed and malformed traces.

use gprl_core::conformance::{ConformanceError, Tolerances, check_trace, check_trace_file};
use gprl_core::envs::{EnvError, NATIVE_IDS};
use std::path::PathBuf;

fn trace_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../testdata/traces")
}

fn trace_path(id: &str) -> PathBuf {
    trace_dir().join(format!("{id}.jsonl"))
}

fn trace_text(id: &str) -> String {
    std::fs::read_to_string(trace_path(id)).expect("committed trace is readable")
}

/// Replays `text` (a trace) with the default tolerances.
fn check_text(text: &str) -> Result<gprl_core::conformance::ConformanceReport, ConformanceError> {
    check_trace(text.as_bytes(), "test", Tolerances::default())
}

/// Replaces the `n`-th step line (1-based, after the header) by `f(line)`.
fn edit_step(text: &str, n: usize, f: impl Fn(&str) -> String) -> String {
    text.lines()
        .enumerate()
        .map(|(i, l)| if i == n { f(l) } else { l.to_string() })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn every_committed_trace_passes() {
    let mut seen = Vec::new();
    for entry in std::fs::read_dir(trace_dir()).expect("trace directory exists") {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("jsonl") {
            continue;
        }
        let report = check_trace_file(&path, Tolerances::default()).expect("trace replays");
        assert!(report.passed(), "{report}");
        assert!(report.steps >= 500, "{report}: too short to mean much");
        assert!(report.episodes >= 3, "{report}");
        assert!(report.recorded_truncations >= 1, "{report}: no truncation recorded");
        // Pendulum never terminates; every other task can.
        if report.env != "Pendulum-v1" {
            assert!(report.recorded_terminations >= 1, "{report}: no termination recorded");
        }
        assert_eq!(report.gymnasium, "1.4.0");
        seen.push(report.env);
    }
    seen.sort();
    let mut expected: Vec<String> = NATIVE_IDS.iter().map(|s| s.to_string()).collect();
    expected.sort();
    assert_eq!(seen, expected, "one trace per native environment");
}

#[test]
fn a_perturbed_next_state_fails() {
    let text = trace_text("CartPole-v1");
    // Shift the first next_state value of step 3 by 1e-6, far beyond the 1e-9 tolerance.
    let perturbed = edit_step(&text, 3, |line| {
        let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
        let x = v["next_state"][0].as_f64().unwrap();
        v["next_state"][0] = serde_json::json!(x + 1e-6);
        v.to_string()
    });
    let report = check_text(&perturbed).unwrap();
    assert!(!report.passed());
    assert!(report.max_state_dev > 9e-7 && report.max_state_dev < 2e-6, "{report}");
    assert_eq!(report.first_failure_line, Some(4));
    // A looser tolerance accepts the same trace.
    let loose = Tolerances { state: 1e-5, obs: 1e-6 };
    assert!(check_trace(perturbed.as_bytes(), "test", loose).unwrap().passed());
}

#[test]
fn perturbed_reward_obs_and_flags_fail() {
    let text = trace_text("Pendulum-v1");
    let reward = edit_step(&text, 2, |line| {
        let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
        v["reward"] = serde_json::json!(v["reward"].as_f64().unwrap() - 1e-7);
        v.to_string()
    });
    let report = check_text(&reward).unwrap();
    assert!(!report.passed() && report.max_reward_dev > 9e-8, "{report}");

    let obs = edit_step(&text, 2, |line| {
        let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
        v["obs"][2] = serde_json::json!(v["obs"][2].as_f64().unwrap() + 1e-5);
        v.to_string()
    });
    let report = check_text(&obs).unwrap();
    assert!(!report.passed() && report.max_obs_dev > 9e-6, "{report}");
    assert_eq!(report.max_state_dev, 0.0);

    let text = trace_text("MountainCar-v0");
    let flag = edit_step(&text, 1, |line| {
        line.replace("\"terminated\": false", "\"terminated\": true")
    });
    let report = check_text(&flag).unwrap();
    assert!(!report.passed());
    assert_eq!(report.terminated_mismatches, 1, "{report}");
    assert_eq!(report.first_failure_line, Some(2));
}

#[test]
fn malformed_traces_are_typed_errors_naming_the_line() {
    let text = trace_text("Acrobot-v1");
    let broken = edit_step(&text, 5, |line| line.replace("\"reward\"", "\"rewrd\""));
    match check_text(&broken) {
        Err(ConformanceError::Parse { line, message, .. }) => {
            assert_eq!(line, 6);
            assert!(message.contains("rewrd"), "{message}");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    let bad_action = edit_step(&text, 2, |line| {
        let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
        v["action"] = serde_json::json!(7);
        v.to_string()
    });
    match check_text(&bad_action) {
        Err(ConformanceError::Env {
            line,
            error: EnvError::BadAction { .. },
            ..
        }) => assert_eq!(line, 3),
        other => panic!("expected a bad-action error, got {other:?}"),
    }
    let short_state = edit_step(&text, 1, |line| {
        let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
        v["state"] = serde_json::json!([0.0, 0.0]);
        v.to_string()
    });
    let err = check_text(&short_state).unwrap_err();
    assert!(matches!(
        err,
        ConformanceError::Env {
            line: 2,
            error: EnvError::StateLength { got: 2, .. },
            ..
        }
    ));
    assert!(err.to_string().starts_with("test:2:"), "{err}");

    let unknown = r#"{"env": "Nope-v0", "gymnasium": "1.4.0", "seed": 0}"#;
    assert!(matches!(
        check_text(unknown),
        Err(ConformanceError::Env {
            line: 1,
            error: EnvError::Unknown { .. },
            ..
        })
    ));
    assert!(matches!(check_text(""), Err(ConformanceError::Empty { .. })));
    assert!(matches!(
        check_text("not json"),
        Err(ConformanceError::Parse { line: 1, .. })
    ));
    let missing = check_trace_file(&trace_dir().join("missing.jsonl"), Tolerances::default()).unwrap_err();
    assert!(matches!(missing, ConformanceError::Io { .. }));
    assert!(missing.to_string().contains("missing.jsonl"), "{missing}");
}
