//! The embedded evaluator: job order, thread-count independence and typed failures.

use std::sync::Arc;

use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_core::bytecode::ActionKind;
use gprl_core::envs;
use gprl_engine::eval::{EpisodeJob, EvalError, Evaluator, PolicyCode};
use gprl_engine::genome::tree::{Node, Team, Tree};

fn policy(nodes: Vec<Node>) -> Arc<PolicyCode> {
    let team = Team {
        trees: vec![Tree::new(nodes).unwrap()],
    };
    Arc::new(PolicyCode::new(team.compile(4, ActionKind::Discrete2).encode()))
}

fn jobs() -> Vec<EpisodeJob> {
    // A good CartPole policy (theta + theta_dot > 0), a bad one (x_dot > 0) and a constant one.
    let good = policy(vec![Node::Add, Node::Var(2), Node::Var(3)]);
    let bad = policy(vec![Node::Var(1)]);
    let constant = policy(vec![Node::Const(1.0)]);
    (0..30)
        .map(|i| EpisodeJob {
            policy: [&good, &bad, &constant][i % 3].clone(),
            seed: 1000 + i as u64,
            descriptor_indices: if i % 2 == 0 { vec![2] } else { Vec::new() },
        })
        .collect()
}

#[test]
fn results_are_in_job_order_and_independent_of_threads() {
    let spec = envs::make("CartPole-v1").unwrap().spec().clone();
    let jobs = jobs();
    let one = EmbeddedEvaluator::new(1).evaluate(&spec, &jobs).unwrap();
    let three = EmbeddedEvaluator::new(3);
    let many = three.evaluate(&spec, &jobs).unwrap();
    assert_eq!(one, many);
    assert_eq!(
        three.evaluate(&spec, &jobs).unwrap(),
        one,
        "a second batch on the same pool"
    );
    assert_eq!(one.len(), jobs.len());
    // Each job alone gives the same result as inside the batch.
    for (job, r) in jobs.iter().zip(&one).step_by(7) {
        assert_eq!(&three.evaluate(&spec, std::slice::from_ref(job)).unwrap()[0], r);
    }
    // The good policy balances far longer than the others; rewards are 1 per step.
    let mean = |k: usize| one.iter().skip(k).step_by(3).map(|r| r.episode_return).sum::<f64>() / 10.0;
    assert!(
        mean(0) > 100.0 && mean(1) < 100.0 && mean(2) < 20.0,
        "{} {} {}",
        mean(0),
        mean(1),
        mean(2)
    );
    for r in &one {
        assert_eq!(r.episode_return, r.steps as f64);
    }
    assert_eq!(one[0].descriptor.len(), 1);
    assert!(one[1].descriptor.is_empty());
    assert_eq!(three.describe(), "3 threads");
}

#[test]
fn bad_bytecode_and_bad_environments_are_typed_errors() {
    let spec = envs::make("CartPole-v1").unwrap().spec().clone();
    let mut js = jobs();
    js[4].policy = Arc::new(PolicyCode::new(b"not bytecode".to_vec()));
    let hash = js[4].policy.hash().to_string();
    for threads in [1, 2] {
        match EmbeddedEvaluator::new(threads).evaluate(&spec, &js) {
            Err(EvalError::JobFailed { policy_hash, seed, .. }) => {
                assert_eq!(policy_hash, hash);
                assert_eq!(seed, 1004);
            }
            other => panic!("expected JobFailed, got {other:?}"),
        }
    }
    // A program for 4 inputs does not fit Acrobot's 6 observations.
    let acrobot = envs::make("Acrobot-v1").unwrap().spec().clone();
    let err = EmbeddedEvaluator::new(1).evaluate(&acrobot, &jobs()[..1]).unwrap_err();
    assert!(matches!(err, EvalError::JobFailed { .. }), "{err:?}");
    // A spec the native environment does not match, and an unknown id.
    let mut altered = spec.clone();
    altered.max_episode_steps = 7;
    let err = EmbeddedEvaluator::new(2).evaluate(&altered, &jobs()).unwrap_err();
    assert!(matches!(err, EvalError::Environment { .. }), "{err:?}");
    altered.id = "NoSuchEnv-v0".into();
    let err = EmbeddedEvaluator::new(1).evaluate(&altered, &jobs()).unwrap_err();
    assert!(err.to_string().contains("NoSuchEnv-v0"), "{err}");
    // An out-of-range descriptor index.
    let mut js = jobs();
    js[0].descriptor_indices = vec![9];
    let err = EmbeddedEvaluator::new(1).evaluate(&spec, &js).unwrap_err();
    assert!(err.to_string().contains("descriptor index 9"), "{err}");
}

#[test]
fn empty_batches_are_fine() {
    let spec = envs::make("CartPole-v1").unwrap().spec().clone();
    assert!(EmbeddedEvaluator::new(2).evaluate(&spec, &[]).unwrap().is_empty());
}
