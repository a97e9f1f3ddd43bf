//! The native environments' specs, seeding, time limits, reset ranges and input errors.

use gprl_core::envs::{
    self, Action, ActionSpace, Env, EnvError, NATIVE, NATIVE_IDS, NATIVE_IMPLEMENTATION, check_action,
};

fn make(id: &str) -> Box<dyn Env> {
    envs::make(id).unwrap()
}

/// An action that never ends these tasks early: no push for the cars, no torque for Acrobot and Pendulum.
fn idle_action(id: &str) -> Action<'static> {
    match id {
        "Acrobot-v1" | "MountainCar-v0" => Action::Discrete(1),
        _ => Action::Continuous(&[0.0]),
    }
}

/// Runs one episode under `policy`, returning the observations after reset and after every step, the steps
/// taken and whether the last one terminated.
fn rollout(
    env: &mut dyn Env,
    seed: u64,
    policy: impl Fn(&[f64], u32) -> Action<'static>,
) -> (Vec<Vec<f64>>, u32, bool) {
    let mut obs = vec![0.0; env.spec().obs_dim()];
    env.reset(seed, &mut obs);
    let mut seen = vec![obs.clone()];
    let mut t = 0;
    loop {
        let step = env.step(policy(&obs, t), &mut obs);
        t += 1;
        seen.push(obs.clone());
        if step.terminated || step.truncated {
            return (seen, t, step.terminated);
        }
    }
}

#[test]
fn specs_name_observations_and_actions() {
    let expected: [(&str, &[&str], &[&str], u32); 5] = [
        (
            "CartPole-v1",
            &["x", "x_dot", "theta", "theta_dot"],
            &["push_left", "push_right"],
            500,
        ),
        (
            "Acrobot-v1",
            &[
                "cos_theta1",
                "sin_theta1",
                "cos_theta2",
                "sin_theta2",
                "theta1_dot",
                "theta2_dot",
            ],
            &["torque_neg", "torque_zero", "torque_pos"],
            500,
        ),
        (
            "MountainCar-v0",
            &["position", "velocity"],
            &["left", "none", "right"],
            200,
        ),
        ("MountainCarContinuous-v0", &["position", "velocity"], &["force"], 999),
        (
            "Pendulum-v1",
            &["cos_theta", "sin_theta", "theta_dot"],
            &["torque"],
            200,
        ),
    ];
    let specs = envs::native_specs();
    assert_eq!(specs.len(), NATIVE_IDS.len());
    for (((id, obs, actions, limit), spec), row) in expected.iter().zip(&specs).zip(&NATIVE) {
        assert_eq!(spec.id, *id);
        assert_eq!(row.id, *id);
        assert_eq!(spec.implementation, NATIVE_IMPLEMENTATION);
        // Each environment declares its own version; every one is still gymnasium 1.4.0, gprl revision 1.
        assert_eq!(spec.version, row.version);
        assert_eq!(spec.version, "1.4.0-gprl1");
        assert_eq!(spec.obs_names, *obs);
        assert_eq!(spec.max_episode_steps, *limit);
        let names = match &spec.action {
            ActionSpace::Discrete { n, names } => {
                assert_eq!(*n as usize, names.len());
                names
            }
            ActionSpace::Box { low, high, names } => {
                let bound = if *id == "Pendulum-v1" { 2.0 } else { 1.0 };
                assert_eq!(low, &vec![-bound]);
                assert_eq!(high, &vec![bound]);
                names
            }
        };
        assert_eq!(names, actions);
        assert_eq!(spec.action.len(), actions.len());
    }
}

#[test]
fn episodes_are_determined_by_the_seed() {
    for id in NATIVE_IDS {
        let policy = |obs: &[f64], t: u32| match id {
            "CartPole-v1" => Action::Discrete(u32::from(obs[2] > 0.0)),
            "Acrobot-v1" => Action::Discrete(t % 3),
            "MountainCar-v0" => Action::Discrete(if obs[1] >= 0.0 { 2 } else { 0 }),
            _ => Action::Continuous(if t & 1 == 0 { &[0.5] } else { &[-1.5] }),
        };
        let (a, _, _) = rollout(make(id).as_mut(), 42, policy);
        // A second instance, and the first one reused after another episode, replay the same episode.
        let mut env = make(id);
        let (b, _, _) = rollout(env.as_mut(), 42, policy);
        let (other, _, _) = rollout(env.as_mut(), 43, policy);
        let (c, _, _) = rollout(env.as_mut(), 42, policy);
        assert_eq!(a, b, "{id}");
        assert_eq!(a, c, "{id}");
        assert_ne!(a[0], other[0], "{id}: seeds 42 and 43 start alike");
    }
}

#[test]
fn time_limits_truncate_at_the_gymnasium_step_counts() {
    for id in [
        "Acrobot-v1",
        "MountainCar-v0",
        "MountainCarContinuous-v0",
        "Pendulum-v1",
    ] {
        let mut env = make(id);
        let limit = env.spec().max_episode_steps;
        for seed in 0..3 {
            let (_, steps, terminated) = rollout(env.as_mut(), seed, |_, _| idle_action(id));
            assert_eq!((steps, terminated), (limit, false), "{id} seed {seed}");
        }
    }
    // CartPole needs a controller to last 500 steps.
    let mut env = make("CartPole-v1");
    for seed in 0..3 {
        let (_, steps, terminated) = rollout(env.as_mut(), seed, |o, _| {
            Action::Discrete(u32::from(o[2] + 0.5 * o[3] + 0.05 * o[0] + 0.1 * o[1] > 0.0))
        });
        assert_eq!((steps, terminated), (500, false), "CartPole seed {seed}");
    }
    // The counter set by set_state is the one the limit reads.
    let mut obs = vec![0.0; 4];
    env.reset(0, &mut obs);
    let state = env.state();
    env.set_state(&state, 498).unwrap();
    assert!(!env.step(Action::Discrete(0), &mut obs).truncated);
    assert!(env.step(Action::Discrete(1), &mut obs).truncated);
}

#[test]
fn terminal_states_end_episodes() {
    // CartPole pushed one way falls over quickly; the terminating step still pays 1, a step beyond it 0.
    let mut env = make("CartPole-v1");
    let (_, steps, terminated) = rollout(env.as_mut(), 0, |_, _| Action::Discrete(1));
    assert!(terminated && steps < 100, "{steps}");
    let mut obs = vec![0.0; 4];
    assert_eq!(env.step(Action::Discrete(1), &mut obs).reward, 0.0);
    // MountainCar pushed along its velocity reaches the flag.
    let mut env = make("MountainCar-v0");
    let (seen, steps, terminated) = rollout(env.as_mut(), 0, |o, _| {
        Action::Discrete(if o[1] >= 0.0 { 2 } else { 0 })
    });
    assert!(terminated && steps < 200, "{steps}");
    assert!(seen.last().unwrap()[0] >= 0.5);
}

#[test]
fn resets_draw_from_gymnasium_ranges() {
    let mut ranges: Vec<(&str, Vec<(f64, f64)>)> = vec![
        ("CartPole-v1", vec![(-0.05, 0.05); 4]),
        ("Acrobot-v1", vec![(-0.1, 0.1); 4]),
        ("MountainCar-v0", vec![(-0.6, -0.4), (0.0, 0.0)]),
        ("MountainCarContinuous-v0", vec![(-0.6, -0.4), (0.0, 0.0)]),
        (
            "Pendulum-v1",
            vec![(-std::f64::consts::PI, std::f64::consts::PI), (-1.0, 1.0)],
        ),
    ];
    for (id, bounds) in ranges.drain(..) {
        let mut env = make(id);
        let mut obs = vec![0.0; env.spec().obs_dim()];
        let mut lowest = vec![f64::INFINITY; bounds.len()];
        let mut highest = vec![f64::NEG_INFINITY; bounds.len()];
        for seed in 0..2000 {
            env.reset(seed, &mut obs);
            let state = env.state();
            assert_eq!(state.len(), bounds.len(), "{id}");
            for (i, (&s, &(lo, hi))) in state.iter().zip(&bounds).enumerate() {
                assert!(
                    s >= lo && s <= hi,
                    "{id} seed {seed}: state[{i}] = {s} outside [{lo}, {hi}]"
                );
                lowest[i] = lowest[i].min(s);
                highest[i] = highest[i].max(s);
            }
            if id == "Acrobot-v1" {
                // Gymnasium casts Acrobot's initial state to float32.
                assert!(state.iter().all(|&s| (s as f32) as f64 == s), "{state:?}");
            }
            // Observations are float32 values.
            assert!(obs.iter().all(|&o| (o as f32) as f64 == o), "{id}: {obs:?}");
        }
        // 2000 draws cover each range to within 1% of its width at both ends.
        for (i, &(lo, hi)) in bounds.iter().enumerate() {
            let slack = (hi - lo) * 0.01;
            assert!(lowest[i] <= lo + slack && highest[i] >= hi - slack, "{id} state[{i}]");
        }
    }
}

#[test]
fn reset_observations_follow_the_state() {
    let mut obs = vec![0.0; 6];
    let mut env = make("Acrobot-v1");
    env.reset(5, &mut obs);
    let s = env.state();
    let expected = [s[0].cos(), s[0].sin(), s[1].cos(), s[1].sin(), s[2], s[3]].map(|v| (v as f32) as f64);
    assert_eq!(obs, expected);
    let mut obs = vec![0.0; 3];
    let mut env = make("Pendulum-v1");
    env.reset(5, &mut obs);
    let s = env.state();
    assert_eq!(obs, [s[0].cos(), s[0].sin(), s[1]].map(|v| (v as f32) as f64));
}

#[test]
fn continuous_actions_are_clipped() {
    // Any two actions beyond a bound give the same next state (gymnasium clips both to the bound); an
    // in-bounds action gives another one.
    for (id, bound) in [("Pendulum-v1", 2.0f32), ("MountainCarContinuous-v0", 1.0)] {
        let mut env = make(id);
        let mut obs = vec![0.0; env.spec().obs_dim()];
        let next = |env: &mut Box<dyn Env>, elapsed: u32, a: f32| {
            let mut obs = vec![0.0; env.spec().obs_dim()];
            env.set_state(&[-0.5, 0.01], elapsed).unwrap();
            let step = env.step(Action::Continuous(&[a]), &mut obs);
            (env.state(), step.reward)
        };
        env.reset(9, &mut obs);
        for elapsed in [0, 7] {
            let (far, far_reward) = next(&mut env, elapsed, bound * 10.0);
            let (near, near_reward) = next(&mut env, elapsed, bound * 1.5);
            let (inside, _) = next(&mut env, elapsed, bound * 0.5);
            assert_eq!(far, near, "{id}");
            assert_ne!(far, inside, "{id}");
            // Pendulum's cost uses the clipped torque, MountainCarContinuous's the raw action.
            assert_eq!(far_reward == near_reward, id == "Pendulum-v1", "{id}");
        }
    }
}

#[test]
fn bad_inputs_are_typed_errors() {
    match envs::make("Nope-v0") {
        Err(EnvError::Unknown { id, known }) => {
            assert_eq!(id, "Nope-v0");
            assert!(known.contains("CartPole-v1"), "{known}");
        }
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("Nope-v0 was made"),
    }
    for id in NATIVE_IDS {
        let mut env = make(id);
        let n = env.state().len();
        let err = env.set_state(&vec![0.0; n + 1], 0).unwrap_err();
        assert_eq!(
            err,
            EnvError::StateLength {
                id: id.to_string(),
                got: n + 1,
                expected: n
            }
        );
        assert!(err.to_string().contains(id), "{err}");
        let spec = env.spec().clone();
        let wrong = match spec.action {
            ActionSpace::Discrete { n, .. } => [Action::Discrete(n), Action::Continuous(&[0.0])],
            ActionSpace::Box { .. } => [Action::Continuous(&[0.0, 0.0]), Action::Discrete(0)],
        };
        for action in wrong {
            assert!(
                matches!(check_action(&spec, action), Err(EnvError::BadAction { .. })),
                "{id} {action:?}"
            );
        }
        assert!(check_action(&spec, idle_action_for(&spec)).is_ok(), "{id}");
    }
}

fn idle_action_for(spec: &envs::EnvSpec) -> Action<'static> {
    match spec.action {
        ActionSpace::Discrete { .. } => Action::Discrete(0),
        ActionSpace::Box { .. } => Action::Continuous(&[0.0]),
    }
}

#[test]
#[should_panic(expected = "discrete action 2 is not below 2")]
fn stepping_with_an_out_of_range_action_panics_with_the_reason() {
    let mut env = make("CartPole-v1");
    let mut obs = vec![0.0; 4];
    env.reset(0, &mut obs);
    env.step(Action::Discrete(2), &mut obs);
}
