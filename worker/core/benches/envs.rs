//! Native environment speed: steps per second of the bare step (a fixed action pattern) against a policy
//! step (a small bytecode policy of 6–8 instructions run by the VM, `action::map_action`, then the step), for
//! every native environment. Each iteration runs `STEPS` steps, resetting whenever an episode ends, so
//! criterion's "elem/s" is steps per second. Run with `cargo bench -p gprl-worker --bench envs`.
//!
//! Three more figures split the policy step's cost: `policy_only` (VM and action mapping alone, on the
//! observations the policy itself meets), `replay_step` (the bare step fed the policy's recorded actions, so
//! in the states the policy drives the environment into, which may cost more than the fixed pattern's) and
//! `run_episode` (whole episodes through `episode::run_episode`, as workers run them).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use gprl_core::action::map_action;
use gprl_core::bytecode::{ActionKind, BinOp, Instr, Program, Vm};
use gprl_core::envs::{self, Action, ActionSpace, Env, NATIVE_IDS};
use gprl_core::episode::{check_fits, run_episode};
use std::hint::black_box;

/// Steps per benchmark iteration.
const STEPS: u64 = 1000;
/// Episodes (seeds 0, 1, …) per `run_episode` iteration.
const EPISODES: u64 = 8;

/// A small policy for `id`: a weighted sum of two observations (and, for three actions, a second output
/// from a third), as a short evolved program would be.
fn policy(id: &str) -> Program {
    let spec = envs::make(id).unwrap().spec().clone();
    let load = |dst, input| Instr::LoadInput { dst, input };
    let konst = |dst, value| Instr::LoadConst { dst, value };
    let bin = |op, dst, a, b| Instr::Binary { op, dst, a, b };
    let (a, b) = match id {
        "CartPole-v1" => (2, 3),
        "Acrobot-v1" => (4, 5),
        "Pendulum-v1" => (1, 2),
        _ => (0, 1),
    };
    // r0 = obs[a] + 0.5 * obs[b]; r1 = obs[b] * 0.5 (for three actions also r2 = -r0).
    let mut code = vec![
        load(0, a),
        load(1, b),
        konst(3, 0.5),
        bin(BinOp::Mul, 1, 1, 3),
        bin(BinOp::Add, 0, 0, 1),
    ];
    let (action, outputs) = match &spec.action {
        ActionSpace::Discrete { n: 2, .. } => (ActionKind::Discrete2, vec![0]),
        ActionSpace::Discrete { .. } => {
            code.push(konst(2, 0.0));
            code.push(bin(BinOp::Sub, 2, 2, 0));
            code.push(bin(BinOp::Max, 1, 1, 2));
            (ActionKind::DiscreteN, vec![0, 1, 2])
        }
        ActionSpace::Box { .. } => {
            code.push(bin(BinOp::Mul, 0, 0, 3));
            (ActionKind::Continuous, vec![0])
        }
    };
    let program = Program {
        n_inputs: spec.obs_dim() as u16,
        n_regs: 4,
        action,
        outputs,
        code,
    };
    check_fits(&program, &spec).expect("bench policy fits its environment");
    program
}

/// The bare step's action for step `t`: a fixed, varied pattern.
fn pattern(space: &ActionSpace, t: u64) -> Action<'static> {
    static FORCES: [f32; 4] = [0.7, -0.3, 1.5, -1.0];
    match space {
        ActionSpace::Discrete { n, .. } => Action::Discrete(((t / 3) % u64::from(*n)) as u32),
        ActionSpace::Box { .. } => Action::Continuous(std::slice::from_ref(&FORCES[(t % 4) as usize])),
    }
}

/// The policy's own trajectory over `STEPS` steps from seed 0: the observation each step saw, the action it
/// chose, and whether the episode ended after it (then the next step starts from the next seed).
struct Trajectory {
    /// Observations, `obs_dim` values per step.
    obs: Vec<f64>,
    /// Actions chosen: a discrete index, or one float32 per box dimension.
    actions: Vec<Recorded>,
    /// The episode ended after this step.
    ended: Vec<bool>,
}

/// One recorded action.
#[derive(Clone)]
enum Recorded {
    /// A discrete action.
    Discrete(u32),
    /// A continuous action's values.
    Continuous(Vec<f32>),
}

impl Recorded {
    /// The action to pass to `Env::step`.
    fn action(&self) -> Action<'_> {
        match self {
            Recorded::Discrete(a) => Action::Discrete(*a),
            Recorded::Continuous(v) => Action::Continuous(v),
        }
    }
}

/// Runs `vm` on `env` for `STEPS` steps from seed 0 (resetting to the next seed when an episode ends).
fn record(vm: &mut Vm, env: &mut dyn Env) -> Trajectory {
    let space = env.spec().action.clone();
    let mut obs = vec![0.0; env.spec().obs_dim()];
    let mut outputs = vec![0.0; vm.n_outputs()];
    let mut scratch = Vec::new();
    let mut t = Trajectory {
        obs: Vec::new(),
        actions: Vec::new(),
        ended: Vec::new(),
    };
    let mut seed = 0u64;
    env.reset(seed, &mut obs);
    for _ in 0..STEPS {
        t.obs.extend_from_slice(&obs);
        vm.eval(&obs, &mut outputs);
        let action = map_action(vm.action_kind(), &outputs, &space, &mut scratch);
        t.actions.push(match action {
            Action::Discrete(a) => Recorded::Discrete(a),
            Action::Continuous(v) => Recorded::Continuous(v.to_vec()),
        });
        let step = env.step(action, &mut obs);
        let ended = step.terminated || step.truncated;
        t.ended.push(ended);
        if ended {
            seed += 1;
            env.reset(seed, &mut obs);
        }
    }
    t
}

/// Total steps of the episodes from seeds `0..EPISODES` under `vm`.
fn episode_steps(vm: &mut Vm, env: &mut dyn Env) -> u64 {
    (0..EPISODES).map(|seed| run_episode(vm, env, seed, &[0]).steps).sum()
}

fn bench_envs(c: &mut Criterion) {
    let mut group = c.benchmark_group("envs");
    group.throughput(Throughput::Elements(STEPS));
    for id in NATIVE_IDS {
        let mut env: Box<dyn Env> = envs::make(id).unwrap();
        let space = env.spec().action.clone();
        let mut obs = vec![0.0; env.spec().obs_dim()];
        let mut seed = 0u64;
        env.reset(seed, &mut obs);
        group.bench_function(BenchmarkId::new("bare_step", id), |bench| {
            bench.iter(|| {
                for t in 0..STEPS {
                    let step = env.step(pattern(&space, t), &mut obs);
                    if step.terminated || step.truncated {
                        seed += 1;
                        env.reset(seed, &mut obs);
                    }
                }
                black_box(&obs);
            })
        });

        let program = policy(id);
        let mut vm = Vm::new(&program);
        let mut outputs = vec![0.0; vm.n_outputs()];
        let mut scratch: Vec<f32> = Vec::with_capacity(space.len());
        env.reset(seed, &mut obs);
        group.bench_function(BenchmarkId::new("policy_step", id), |bench| {
            bench.iter(|| {
                for _ in 0..STEPS {
                    vm.eval(&obs, &mut outputs);
                    let action = map_action(vm.action_kind(), &outputs, &space, &mut scratch);
                    let step = env.step(action, &mut obs);
                    if step.terminated || step.truncated {
                        seed += 1;
                        env.reset(seed, &mut obs);
                    }
                }
                black_box(&obs);
            })
        });

        let trajectory = record(&mut vm, env.as_mut());
        let dim = obs.len();
        group.bench_function(BenchmarkId::new("policy_only", id), |bench| {
            bench.iter(|| {
                for o in trajectory.obs.chunks_exact(dim) {
                    vm.eval(black_box(o), &mut outputs);
                    let action = map_action(vm.action_kind(), &outputs, &space, &mut scratch);
                    black_box(action);
                }
            })
        });
        group.bench_function(BenchmarkId::new("replay_step", id), |bench| {
            bench.iter(|| {
                let mut seed = 0u64;
                env.reset(seed, &mut obs);
                for (a, &ended) in trajectory.actions.iter().zip(&trajectory.ended) {
                    env.step(a.action(), &mut obs);
                    if ended {
                        seed += 1;
                        env.reset(seed, &mut obs);
                    }
                }
                black_box(&obs);
            })
        });

        let steps = episode_steps(&mut vm, env.as_mut());
        group.throughput(Throughput::Elements(steps));
        group.bench_function(BenchmarkId::new("run_episode", id), |bench| {
            bench.iter(|| black_box(episode_steps(&mut vm, env.as_mut())))
        });
        group.throughput(Throughput::Elements(STEPS));
    }
    group.finish();
}

criterion_group!(benches, bench_envs);
criterion_main!(benches);
