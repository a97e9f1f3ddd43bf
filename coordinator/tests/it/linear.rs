//! Linear GP: effective-code analysis on hand-built programs, the compiled bytecode against the reference
//! interpreter (property test), the variation operators keeping programs valid, the complexity table, the
//! readable form, and the engine end to end (determinism, resume, a CartPole run that balances).

use crate::common;

use gprl_coordinator::embedded::EmbeddedEvaluator;
use gprl_coordinator::output::RunDir;
use gprl_coordinator::output::policy::PolicyFile;
use gprl_coordinator::session::{self, StopFlag, TrainOutcome};
use gprl_core::bytecode::{ActionKind, Limits, Program, Vm};
use gprl_core::envs::{self, EnvSpec};
use gprl_core::rng::{rng_from_seed, unit_f64};
use gprl_engine::config::presets;
use gprl_engine::config::{RunConfig, Selection};
use gprl_engine::finish::pick::PickRule;
use gprl_engine::genome::linear::variation::{micro, mutate, random_program, segment_crossover};
use gprl_engine::genome::linear::{Instruction, LinearConfig, LinearProgram, Op, effective};
use gprl_engine::genome::tree::FunctionSet;
use gprl_engine::genome::{Genome, GenomeKind, Shape};
use gprl_engine::progress::Silent;
use proptest::prelude::*;

use common::StopAt;

/// `r[dst] = op(a, b)`.
fn ins(op: Op, dst: u8, a: u16, b: u16) -> Instruction {
    Instruction { op, dst, a, b }
}

/// A program with 2 calculation registers, 2 inputs (registers 2, 3) and 2 constants (4, 5: values 1.5, −2).
fn program(outputs: u8, code: Vec<Instruction>) -> LinearProgram {
    LinearProgram {
        calc: 2,
        outputs,
        inputs: 2,
        constants: vec![1.5, -2.0],
        code,
    }
}

/// Asserts that the effective instructions of `p` are those marked `1` in `expected`.
fn check(p: &LinearProgram, expected: &[u8]) {
    let got: Vec<u8> = effective(&p.code, p.calc, p.outputs)
        .into_iter()
        .map(u8::from)
        .collect();
    assert_eq!(got, expected, "{:?}", p.code);
}

#[test]
fn effective_code_is_what_can_reach_an_output() {
    use Op::*;
    // Only the last write of r0 counts; r1 is never read.
    check(
        &program(1, vec![ins(Add, 0, 2, 3), ins(Mul, 1, 2, 2), ins(Sub, 0, 2, 4)]),
        &[0, 0, 1],
    );
    // r1 feeds r0: both count; the earlier write of r1 is overwritten before it is read.
    check(
        &program(1, vec![ins(Mul, 1, 3, 3), ins(Add, 1, 2, 4), ins(Mul, 0, 1, 3)]),
        &[0, 1, 1],
    );
    // A conditional write leaves the old value possible: the write before it counts too, and so does the
    // comparison guarding it.
    check(
        &program(1, vec![ins(Add, 0, 2, 3), ins(IfGt, 0, 2, 4), ins(Sub, 0, 3, 5)]),
        &[1, 1, 1],
    );
    // A comparison guarding a non-effective instruction is not effective; nor is a trailing one.
    check(
        &program(
            1,
            vec![
                ins(Add, 0, 2, 3),
                ins(IfLt, 0, 2, 4),
                ins(Sub, 1, 3, 5),
                ins(IfGt, 0, 2, 3),
            ],
        ),
        &[1, 0, 0, 0],
    );
    // A chain of comparisons before an effective instruction is all effective; each reads its operands.
    check(
        &program(
            1,
            vec![
                ins(Add, 1, 2, 2),
                ins(IfGt, 0, 1, 4),
                ins(IfLt, 0, 3, 5),
                ins(Mul, 0, 2, 3),
            ],
        ),
        &[1, 1, 1, 1],
    );
    // Unary operations read only `a`: the instruction writing r1 (named by the ignored `b`) is not effective.
    check(&program(1, vec![ins(Add, 1, 2, 3), ins(Sin, 0, 2, 1)]), &[0, 1]);
    // Two outputs: r1 is an output too.
    check(&program(2, vec![ins(Add, 1, 2, 3), ins(Sin, 0, 2, 1)]), &[1, 1]);
    // Reading a register before anything writes it reads 0, and needs no instruction.
    check(&program(1, vec![ins(Add, 0, 1, 2)]), &[1]);
    check(&program(1, vec![]), &[]);
}

#[test]
fn complexity_counts_effective_instructions_by_the_linear_table() {
    use Op::*;
    // + − × 1, ÷ 2, log 3, exp, sin and the comparisons 4; the dead instruction (a div) costs nothing.
    let p = program(
        1,
        vec![
            ins(Div, 1, 2, 3),
            ins(Add, 0, 2, 3),
            ins(Log, 0, 0, 0),
            ins(IfGt, 0, 2, 4),
            ins(Div, 0, 0, 5),
            ins(Exp, 0, 0, 0),
        ],
    );
    check(&p, &[0, 1, 1, 1, 1, 1]);
    assert_eq!(p.complexity(), 1 + 3 + 4 + 2 + 4);
    assert_eq!(program(1, vec![ins(Mul, 1, 2, 3)]).complexity(), 0);
}

/// The shape of a policy with `n_inputs` inputs and `n_outputs` continuous outputs (discrete-2 for one).
fn shape(n_inputs: usize, n_outputs: usize) -> Shape {
    Shape {
        n_inputs,
        kind: if n_outputs == 1 {
            ActionKind::Discrete2
        } else {
            ActionKind::Continuous
        },
        n_outputs,
    }
}

/// The outputs of the compiled program on the VM.
fn run_vm(program: &Program, inputs: &[f64]) -> Vec<f64> {
    let mut vm = Vm::new(program);
    let mut out = vec![0.0; program.outputs.len()];
    vm.eval(inputs, &mut out);
    out
}

/// Equal bits, or both NaN (payloads are not specified).
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// A random instruction over `n` registers (`calc` calculation registers), any operation.
fn arb_instruction(calc: u8, n: u16) -> impl Strategy<Value = Instruction> {
    let ops = Op::set(FunctionSet::Extended).to_vec();
    (proptest::sample::select(ops), 0..calc, 0..n, 0..n).prop_map(|(op, dst, a, b)| Instruction { op, dst, a, b })
}

/// A random program of 3 inputs and `outputs` outputs, with comparisons and unary operations in any place.
fn arb_program() -> impl Strategy<Value = LinearProgram> {
    (1u8..=3, 3u8..=5, proptest::collection::vec(-4.0f64..4.0, 0..4)).prop_flat_map(|(outputs, calc, constants)| {
        let n = u16::from(calc) + 3 + constants.len() as u16;
        proptest::collection::vec(arb_instruction(calc, n), 0..24).prop_map(move |code| LinearProgram {
            calc,
            outputs,
            inputs: 3,
            constants: constants.clone(),
            code,
        })
    })
}

/// Inputs including the values where protected operators and comparisons change branch.
fn arb_input() -> impl Strategy<Value = f64> {
    prop_oneof![
        -5.0f64..5.0,
        Just(0.0),
        Just(-0.0),
        Just(1e-5),
        Just(40.0),
        Just(f64::NAN),
        Just(f64::INFINITY),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Only the effective code is compiled, and it computes what the whole program does, bit for bit.
    #[test]
    fn compiled_effective_code_agrees_with_the_interpreter(
        p in arb_program(),
        inputs in proptest::collection::vec(proptest::collection::vec(arb_input(), 3), 1..6),
    ) {
        let s = shape(3, usize::from(p.outputs));
        let compiled = p.compile(&s).unwrap();
        compiled.validate(&Limits::default()).unwrap();
        let effective_count = effective(&p.code, p.calc, p.outputs).iter().filter(|e| **e).count();
        let loads = compiled
            .code
            .iter()
            .filter(|i| matches!(i, gprl_core::bytecode::Instr::LoadInput { .. } | gprl_core::bytecode::Instr::LoadConst { .. }))
            .count();
        prop_assert_eq!(compiled.code.len(), effective_count + loads);
        // Decoding the shipped bytes gives the same program.
        prop_assert_eq!(&Program::decode(&compiled.encode(), &Limits::default()).unwrap(), &compiled);
        for x in &inputs {
            let want = p.eval(x);
            let got = run_vm(&compiled, x);
            prop_assert!(want.iter().zip(&got).all(|(a, b)| same(*a, *b)), "{:?}: {:?} vs {:?}", p.code, want, got);
        }
    }
}

/// The linear preset of CartPole-v1 (its shape: 4 inputs, discrete-2).
fn cartpole() -> (RunConfig, EnvSpec, Shape) {
    let cfg = RunConfig::build_for(Some("CartPole-v1"), Some(GenomeKind::Linear), None, None).unwrap();
    let env = envs::make("CartPole-v1").unwrap().spec().clone();
    let shape = Shape::of(&env);
    (cfg, env, shape)
}

#[test]
fn variation_keeps_programs_valid() {
    let (mut cfg, _, _) = cartpole();
    cfg.linear.function_set = FunctionSet::Extended;
    cfg.linear.max_length = 12;
    let mut rng = rng_from_seed(7);
    // Every action kind: discrete-2, argmax over 3 (Acrobot), and 6 continuous outputs (more than 4: the
    // calculation registers grow to hold them).
    for (n_inputs, n_outputs, kind) in [
        (4, 1, ActionKind::Discrete2),
        (6, 3, ActionKind::DiscreteN),
        (17, 6, ActionKind::Continuous),
    ] {
        let shape = Shape {
            n_inputs,
            kind,
            n_outputs,
        };
        let mut population: Vec<LinearProgram> =
            (0..20).map(|_| random_program(&shape, &cfg.linear, &mut rng)).collect();
        for p in &population {
            assert!((2..=5).contains(&p.code.len()));
            assert_eq!(
                p.constants,
                (1..=cfg.linear.constants).map(|c| c as f64).collect::<Vec<_>>()
            );
            assert!(usize::from(p.calc) >= n_outputs.max(4));
        }
        for step in 0..3000 {
            let i = (unit_f64(&mut rng) * population.len() as f64) as usize;
            let j = (unit_f64(&mut rng) * population.len() as f64) as usize;
            let child = match step % 3 {
                0 => mutate(&population[i], &cfg.linear, &mut rng),
                1 => segment_crossover(&population[i], &population[j], &cfg.linear, &mut rng),
                _ => {
                    let mut c = population[i].clone();
                    micro(&mut c, &cfg.linear, &mut rng);
                    c
                }
            };
            child.check(&shape).unwrap();
            assert!(!child.code.is_empty() && child.code.len() <= cfg.linear.max_length);
            child.compile(&shape).unwrap().validate(&Limits::default()).unwrap();
            population[i] = child;
        }
    }
}

#[test]
fn mutation_follows_the_rates() {
    // Delete 0.6, insert 0.3, swap 0.1 (and micro 0.5 on top, which keeps the length): from length 5, the
    // lengths after one mutation are 4, 6 or 5 in those proportions.
    let (cfg, _, shape) = cartpole();
    let mut rng = rng_from_seed(1);
    let mut counts = [0usize; 3];
    let n = 20_000;
    for _ in 0..n {
        let mut p = random_program(&shape, &cfg.linear, &mut rng);
        while p.code.len() < 5 {
            p = mutate(
                &p,
                &LinearConfig {
                    p_delete: 0.0,
                    ..cfg.linear
                },
                &mut rng,
            );
        }
        p.code.truncate(5);
        match mutate(&p, &cfg.linear, &mut rng).code.len() {
            4 => counts[0] += 1,
            6 => counts[1] += 1,
            _ => counts[2] += 1,
        }
    }
    let share = |c: usize| c as f64 / n as f64;
    assert!((share(counts[0]) - 0.6).abs() < 0.02, "{counts:?}");
    assert!((share(counts[1]) - 0.3).abs() < 0.02, "{counts:?}");
    assert!((share(counts[2]) - 0.1).abs() < 0.02, "{counts:?}");
}

#[test]
fn the_readable_form_is_straight_line_code_with_observation_names() {
    use Op::*;
    let (_, env, shape) = cartpole();
    // Registers: r0–r3, x 4, x_dot 5, theta 6, theta_dot 7, constants 8 (3.1) and 9 (0.5).
    let p = |code| LinearProgram {
        calc: 4,
        outputs: 1,
        inputs: 4,
        constants: vec![3.1, 0.5],
        code,
    };
    let guarded = p(vec![
        ins(Mul, 0, 7, 8),
        ins(Div, 2, 4, 4),
        ins(IfGt, 0, 6, 9),
        ins(Add, 0, 0, 4),
    ]);
    let text = guarded.readable(&env, &shape).unwrap();
    assert_eq!(
        text.formula,
        "r0 = theta_dot · 3.1\nif theta > 0.5:\n  r0 = r0 + x\naction = r0 > 0"
    );
    assert_eq!(text.simplified_complexity, 1 + 4 + 1);
    assert_eq!(text.features.into_iter().collect::<Vec<_>>(), vec![0, 2, 3]);
    // Without a comparison the policy is also one expression (tree GP's printer, after exact simplification).
    let straight = p(vec![ins(Mul, 1, 7, 8), ins(Add, 0, 1, 6)]);
    assert_eq!(
        straight.readable(&env, &shape).unwrap().formula,
        "r1 = theta_dot · 3.1\nr0 = r1 + theta\naction = r0 > 0\n≡ action = (theta_dot·3.1 + theta) > 0"
    );
    // A chain of comparisons is spelled out as the one condition it is (the bytecode's skip semantics).
    let chain = p(vec![ins(IfGt, 0, 6, 9), ins(IfLt, 0, 7, 8), ins(Add, 0, 4, 5)]);
    assert_eq!(
        chain.readable(&env, &shape).unwrap().formula,
        "if not (theta > 0.5) or theta_dot < 3.1:\n  r0 = x + x_dot\naction = r0 > 0"
    );
    // Nothing effective: the output is 0.
    assert_eq!(
        p(vec![ins(Add, 1, 4, 5)]).readable(&env, &shape).unwrap().formula,
        "action = 0 > 0\n≡ action = 0 > 0"
    );
}

#[test]
fn one_expression_forms_compute_the_program() {
    let (cfg, _, _) = cartpole();
    let mut rng = rng_from_seed(5);
    let shape = shape(3, 2);
    let mut checked = 0;
    for _ in 0..2000 {
        let mut p = random_program(
            &shape,
            &LinearConfig {
                function_set: FunctionSet::Extended,
                ..cfg.linear
            },
            &mut rng,
        );
        p.code.retain(|i| !i.op.is_branch());
        let Some(team) = gprl_engine::genome::linear::readable::one_expression(&p) else {
            continue;
        };
        checked += 1;
        for _ in 0..5 {
            let x: Vec<f64> = (0..3).map(|_| unit_f64(&mut rng) * 8.0 - 4.0).collect();
            let (a, b) = (p.eval(&x), team.simplified().eval(&x));
            assert!(
                a.iter().zip(&b).all(|(a, b)| same(*a, *b)),
                "{:?}: {a:?} vs {b:?}",
                p.code
            );
        }
    }
    assert!(checked > 1000, "{checked}");
}

#[test]
fn every_preset_has_a_linear_form() {
    for env in [
        "CartPole-v1",
        "Acrobot-v1",
        "MountainCar-v0",
        "Pendulum-v1",
        "MountainCarContinuous-v0",
        "Hopper-v5",
    ] {
        let tree = presets::preset(env);
        let linear = presets::preset_for(env, GenomeKind::Linear);
        linear.validate().unwrap();
        assert_eq!(linear.genome.kind, GenomeKind::Linear);
        assert_eq!(tree.genome.kind, GenomeKind::Tree);
        // The family's sizes and budget, the paper's linear-GP search.
        assert_eq!(
            (
                linear.evolution.mu,
                linear.evolution.lambda,
                linear.evolution.generations
            ),
            (tree.evolution.mu, tree.evolution.lambda, tree.evolution.generations),
            "{env}"
        );
        assert_eq!(linear.schedule, tree.schedule);
        assert_eq!((linear.evolution.p_crossover, linear.evolution.p_mutation), (0.0, 1.0));
        assert_eq!(
            (linear.evolution.selection, linear.evolution.tournament_size),
            (Selection::Tournament, 5)
        );
        assert_eq!(linear.pick.rule, PickRule::Best);
        assert_eq!(linear.linear.function_set, tree.tree.function_set);
        assert_eq!(tree.evolution.selection, Selection::Nsga2);
    }
    // `[genome] kind` in a file chooses the linear preset as the flag does; the flag overrides the file.
    let file = "[genome]\nkind = \"linear\"\n";
    let from_file = RunConfig::build(Some("Pendulum-v1"), Some(("f.toml", file)), None).unwrap();
    assert_eq!(from_file, presets::preset_for("Pendulum-v1", GenomeKind::Linear));
    let flag = RunConfig::build_for(
        Some("Pendulum-v1"),
        Some(GenomeKind::Tree),
        Some(("f.toml", file)),
        None,
    )
    .unwrap();
    assert_eq!(flag.genome.kind, GenomeKind::Tree);
    // NSGA-II is an option for linear GP, one key away; a bad section names its key.
    let nsga = RunConfig::build_for(
        Some("Pendulum-v1"),
        Some(GenomeKind::Linear),
        Some(("f.toml", "[evolution]\nselection = \"nsga2\"\n")),
        None,
    )
    .unwrap();
    assert_eq!(nsga.evolution.selection, Selection::Nsga2);
    let err = RunConfig::build_for(
        Some("Pendulum-v1"),
        Some(GenomeKind::Linear),
        Some(("f.toml", "[linear]\ncalc_registers = 0\n")),
        None,
    )
    .unwrap_err();
    assert!(err.to_string().contains("linear.calc_registers"), "{err}");
    // The printed configuration reads back to itself.
    let text = presets::preset_for("Acrobot-v1", GenomeKind::Linear).to_toml().unwrap();
    assert_eq!(
        RunConfig::build(None, Some(("p.toml", &text)), None).unwrap(),
        presets::preset_for("Acrobot-v1", GenomeKind::Linear)
    );
}

fn fresh_dir(name: &str) -> RunDir {
    common::fresh_dir("linear", name)
}

fn read(dir: &RunDir, name: &str) -> Vec<u8> {
    std::fs::read(dir.file(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.file(name).display()))
}

/// The linear preset of `env`, cut to `generations` and a 100-episode test.
fn reduced(env: &str, generations: u32, seed: u64) -> (RunConfig, EnvSpec) {
    let text = format!("seed = {seed}\n[evolution]\ngenerations = {generations}\n[test]\nepisodes = 100\n");
    let cfg = RunConfig::build_for(Some(env), Some(GenomeKind::Linear), Some(("r.toml", &text)), None).unwrap();
    (cfg, envs::make(env).unwrap().spec().clone())
}

fn finished(outcome: TrainOutcome) -> Box<session::RunSummary> {
    match outcome {
        TrainOutcome::Finished(s) => s,
        other => panic!("expected a finished run, got {other:?}"),
    }
}

#[test]
fn linear_runs_are_deterministic_resumable_and_their_policy_files_verify() {
    let (cfg, env) = reduced("Pendulum-v1", 6, 3);
    let train = |dir: &RunDir, threads| {
        session::train(
            &cfg,
            &env,
            &EmbeddedEvaluator::new(threads),
            dir,
            &StopFlag::new(),
            &mut Silent,
        )
        .unwrap()
    };
    let a = fresh_dir("det-a");
    let b = fresh_dir("det-b");
    finished(train(&a, 2));
    finished(train(&b, 1));
    assert_eq!(read(&a, "front.json"), read(&b, "front.json"));
    assert_eq!(read(&a, "policy.json"), read(&b, "policy.json"));

    // Stopped after generation 2 and resumed: the tournaments draw from the checkpointed stream.
    let cut = fresh_dir("cut");
    let stop = StopFlag::new();
    let outcome = session::train(
        &cfg,
        &env,
        &EmbeddedEvaluator::new(2),
        &cut,
        &stop,
        &mut StopAt {
            at: 2,
            stop: stop.clone(),
        },
    )
    .unwrap();
    assert_eq!(outcome, TrainOutcome::Stopped { generation: Some(2) });
    let ck = gprl_coordinator::output::checkpoint::load(&cut).unwrap();
    assert_eq!(ck.genome, GenomeKind::Linear);
    finished(session::resume(&cut, &EmbeddedEvaluator::new(2), &StopFlag::new(), &mut Silent).unwrap());
    assert_eq!(read(&a, "front.json"), read(&cut, "front.json"));
    assert_eq!(read(&a, "policy.json"), read(&cut, "policy.json"));

    // The policy file names its genome, holds the program and verifies against it; an edited constant is caught.
    let text = String::from_utf8(read(&a, "policy.json")).unwrap();
    let policy: PolicyFile = serde_json::from_str(&text).unwrap();
    assert_eq!(policy.genome_kind, GenomeKind::Linear);
    assert!(
        text.contains("\"genome\": \"linear\"") && text.contains("\"linear\": {"),
        "{text}"
    );
    policy.verify().unwrap();
    let mut edited: serde_json::Value = serde_json::from_str(&text).unwrap();
    let program: LinearProgram = serde_json::from_value(edited["linear"].clone()).unwrap();
    let eff = program.effective();
    if let Some(k) =
        (0..program.constants.len()).find(|&k| {
            program.code.iter().zip(&eff).any(|(i, e)| {
                *e && (usize::from(i.a) == 4 + 3 + k || (i.op.reads_b() && usize::from(i.b) == 4 + 3 + k))
            })
        })
    {
        edited["linear"]["constants"][k] = serde_json::json!(program.constants[k] + 1.0);
        let edited: PolicyFile = serde_json::from_value(edited).unwrap();
        assert!(edited.verify().is_err());
    }
}

#[test]
fn cartpole_balances_with_a_short_linear_run() {
    let (cfg, env) = reduced("CartPole-v1", 60, 0);
    let dir = fresh_dir("cartpole");
    let s = finished(
        session::train(
            &cfg,
            &env,
            &EmbeddedEvaluator::new(2),
            &dir,
            &StopFlag::new(),
            &mut Silent,
        )
        .unwrap(),
    );
    let policy: PolicyFile = serde_json::from_slice(&read(&dir, "policy.json")).unwrap();
    assert!(
        policy.test_mean >= 475.0,
        "test mean {} of {}",
        policy.test_mean,
        policy.formula
    );
    assert!(s.run.train_episodes > 0);
}
