//! The exported Python, C and Rust code against the VM, with the real toolchains, on programs built by hand to
//! reach every opcode and every edge the semantics define: the protected operators on both sides of their
//! thresholds, NaN in comparisons, `SELECT` and skips, chains of skips, a skip as the last instruction,
//! signed zeros, float32 rounding and overflow, clipping, and argmax ties; then tree and linear genomes
//! compiled from their text. Each case first asserts that its observations really reach those edges (on the
//! VM), so a pass cannot come from observations that never exercise them; a tampered export must fail.

use gprl_coordinator::export::check::{self, Observations, Outcome};
use gprl_coordinator::export::{self, CODE_LANGS, Exportable, Lang};
use gprl_core::bytecode::{ActionKind, BinOp, Cmp, Instr, Program, UnOp, Vm};
use gprl_core::envs::{self, ActionSpace, EnvSpec};
use gprl_engine::genome::linear::{Instruction, LinearProgram, Op};
use gprl_engine::genome::tree::{Team, Tree};
use gprl_engine::genome::{Genome, Shape};

/// True when the language's toolchain runs here.
fn installed(lang: Lang) -> bool {
    std::process::Command::new(check::tool(lang))
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Runs `code` (or each language's fresh export) through every installed toolchain; the outcomes. Rust is
/// always installed where cargo runs this, so at least one language is really checked.
fn outcomes(x: &Exportable, obs: &Observations, name: &str, code: Option<(Lang, String)>) -> Vec<(Lang, Outcome)> {
    assert!(installed(Lang::Rust), "rustc runs where cargo does");
    let work = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("export-{name}-{}", std::process::id()));
    let langs: Vec<Lang> = match &code {
        Some((l, _)) => vec![*l],
        None => CODE_LANGS.to_vec(),
    };
    let mut all = Vec::new();
    for lang in langs {
        if !installed(lang) {
            eprintln!("{lang}: toolchain not installed, not checked");
            continue;
        }
        let text = match &code {
            Some((_, t)) => t.clone(),
            None => export::export(x, lang).unwrap(),
        };
        all.push((lang, check::check(x, lang, &text, obs, &work.join(lang.name()))));
    }
    let _ = std::fs::remove_dir_all(&work);
    all
}

/// Every installed language computes the VM's action on every observation.
fn check_identical(x: &Exportable, obs: &Observations, name: &str) {
    for (lang, outcome) in outcomes(x, obs, name, None) {
        assert!(outcome.passed(), "{name}, {lang}: {outcome}");
        assert_eq!(
            outcome,
            Outcome::Identical {
                checked: obs.rows.len()
            },
            "{name}, {lang}"
        );
    }
}

/// The VM's outputs (before the action mapping) on every observation.
fn vm_outputs(p: &Program, obs: &Observations) -> Vec<Vec<f64>> {
    let mut vm = Vm::new(p);
    obs.rows
        .iter()
        .map(|r| {
            let mut out = vec![0.0; p.outputs.len()];
            vm.eval(r, &mut out);
            out
        })
        .collect()
}

fn spec(id: &str, obs_names: &[&str], action: ActionSpace) -> EnvSpec {
    EnvSpec {
        id: id.to_string(),
        implementation: "hand-built".to_string(),
        version: "1".to_string(),
        obs_names: obs_names.iter().map(|s| s.to_string()).collect(),
        action,
        max_episode_steps: 1,
    }
}

fn bin(op: BinOp, dst: u8, a: u8, b: u8) -> Instr {
    Instr::Binary { op, dst, a, b }
}

fn un(op: UnOp, dst: u8, a: u8) -> Instr {
    Instr::Unary { op, dst, a }
}

#[test]
fn every_opcode_and_edge_case_computes_the_vms_action() {
    use BinOp::*;
    use UnOp::*;
    let code = vec![
        Instr::LoadInput { dst: 0, input: 0 },
        Instr::LoadInput { dst: 1, input: 1 },
        Instr::LoadInput { dst: 2, input: 2 },
        bin(Div, 3, 0, 1),
        un(Exp, 4, 0),
        un(Log, 5, 1),
        un(Sin, 6, 2),
        un(Cos, 7, 0),
        un(Tanh, 8, 1),
        bin(Min, 9, 0, 1),
        bin(Max, 10, 1, 0),
        bin(Gt, 11, 0, 1),
        bin(Lt, 12, 0, 1),
        un(Neg, 13, 0),
        un(Abs, 14, 13),
        Instr::Mov { dst: 15, a: 3 },
        // NaN for an infinite observation.
        bin(Sub, 16, 0, 0),
        Instr::Select {
            dst: 17,
            cond: 16,
            a: 1,
            b: 2,
        },
        bin(Add, 18, 4, 5),
        bin(Mul, 19, 18, 0),
        Instr::LoadConst { dst: 20, value: 1.5 },
        // A chain: r20 += r0 runs when r0 <= r1 (the second skip skipped), or when both hold.
        Instr::SkipUnless {
            cmp: Cmp::Gt,
            a: 0,
            b: 1,
        },
        Instr::SkipUnless {
            cmp: Cmp::Lt,
            a: 2,
            b: 20,
        },
        bin(Add, 20, 20, 0),
        // NaN > r0 is false: the constant is not written.
        Instr::SkipUnless {
            cmp: Cmp::Gt,
            a: 16,
            b: 0,
        },
        Instr::LoadConst { dst: 21, value: 7.0 },
        // A guarded -0.0 over the initial 0.0 is a write.
        Instr::SkipUnless {
            cmp: Cmp::Lt,
            a: 2,
            b: 21,
        },
        Instr::LoadConst { dst: 22, value: -0.0 },
        // Constants folded at export: e^2 and its comparison, decided.
        Instr::LoadConst { dst: 23, value: 2.0 },
        un(Exp, 23, 23),
        // A skip as the last instruction skips nothing.
        Instr::SkipUnless {
            cmp: Cmp::Lt,
            a: 0,
            b: 1,
        },
    ];
    let outputs = vec![
        3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 17, 19, 20, 21, 22, 23, 0, 19,
    ];
    let n = outputs.len();
    let mut low = vec![f32::NEG_INFINITY; n];
    let mut high = vec![f32::INFINITY; n];
    // -0.0 against a bound of 0.0 stays -0.0; and ordinary clipping.
    (low[n - 2], high[n - 2]) = (0.0, 1.0);
    (low[n - 1], high[n - 1]) = (-2.0, 2.0);
    let env = spec(
        "Every-Opcode",
        &["a", "b", "c"],
        ActionSpace::Box {
            low,
            high,
            names: (0..n).map(|i| format!("out{i}")).collect(),
        },
    );
    let program = Program {
        n_inputs: 3,
        n_regs: 24,
        action: ActionKind::Continuous,
        outputs,
        code,
    };
    let x = Exportable::from_program(program.clone(), env, "every opcode".to_string()).unwrap();
    let obs = check::observations(&x, 3000);
    assert!(obs.source.contains("random ones"), "{}", obs.source);

    // The observations reach both sides of every protected operator, NaN, infinities and signed zeros.
    let out = vm_outputs(&program, &obs);
    let both = |k: usize, fallback: f64, what: &str| {
        assert!(out.iter().any(|o| o[k] == fallback), "{what}: no fallback");
        assert!(
            out.iter().any(|o| o[k] != fallback && o[k].is_finite()),
            "{what}: no computed value"
        );
    };
    both(0, 10000.0, "division");
    both(1, 100000.0, "exp");
    both(2, 10000.0, "log");
    assert!(out.iter().any(|o| o[0].is_nan()), "a NaN quotient");
    assert!(out.iter().any(|o| o[14].is_infinite()), "an infinite product");
    assert!(
        out.iter().any(|o| o[14].is_finite() && (o[14] as f32).is_infinite()),
        "a float32 overflow"
    );
    assert!(
        out.iter().any(|o| o[10].to_bits() == (-0.0f64).to_bits()),
        "-0.0 from NEG"
    );
    assert!(
        out.iter().any(|o| o[17].to_bits() == (-0.0f64).to_bits()),
        "a guarded -0.0"
    );
    assert!(
        out.iter().any(|o| o[15] == 1.5) && out.iter().any(|o| o[15] != 1.5),
        "the skip chain both ways"
    );
    assert!(
        obs.rows.iter().any(|r| r[0] == -0.0 && r[0].is_sign_negative()),
        "-0.0 observed"
    );
    check_identical(&x, &obs, "every-opcode");

    // The straight-line code folded the constants and kept the observation's operations.
    let rust = export::export(&x, Lang::Rust).unwrap();
    assert!(rust.contains(&format!("{:?}_f64", 2.0f64.exp())), "{rust}");
    assert!(rust.contains("let r3 = pdiv(a, b);"), "{rust}");
}

#[test]
fn argmax_ties_nan_and_signed_zeros_on_real_acrobot_episodes() {
    let env = envs::make("Acrobot-v1").unwrap().spec().clone();
    let program = Program {
        n_inputs: 6,
        n_regs: 5,
        action: ActionKind::DiscreteN,
        outputs: vec![2, 3, 4],
        code: vec![
            Instr::LoadInput { dst: 0, input: 4 },
            Instr::LoadInput { dst: 1, input: 5 },
            // ±0.0 (the sign of theta1_dot), NaN for infinities.
            bin(BinOp::Mul, 2, 0, 3),
            bin(BinOp::Gt, 3, 1, 4),
            bin(BinOp::Lt, 4, 0, 1),
        ],
    };
    let x = Exportable::from_program(program.clone(), env, "ties".to_string()).unwrap();
    let obs = check::observations(&x, 3000);
    assert!(obs.source.contains("episodes of Acrobot-v1"), "{}", obs.source);
    let out = vm_outputs(&program, &obs);
    let tie = |o: &Vec<f64>| {
        let best = o
            .iter()
            .cloned()
            .fold(f64::NEG_INFINITY, |a, b| if b > a { b } else { a });
        o.iter().filter(|&&v| v == best).count() >= 2
    };
    assert!(out.iter().any(tie), "ties at the maximum");
    assert!(out.iter().any(|o| o[0].is_nan()), "a NaN output");
    assert!(
        out.iter().any(|o| o[0].to_bits() == (-0.0f64).to_bits() && o[1] == 0.0),
        "-0.0 ties 0.0"
    );
    check_identical(&x, &obs, "argmax");
}

#[test]
fn tree_teams_compiled_from_formulas_compute_the_vms_action() {
    let team = |texts: &[&str]| Team {
        trees: texts.iter().map(|t| t.parse::<Tree>().unwrap()).collect(),
    };
    let cases: [(&str, Team); 3] = [
        (
            "MountainCarContinuous-v0",
            team(&["add(div(x1, sub(x0, -0.5)), if(sub(x0, 0.1), exp(mul(x1, 400)), log(mul(x1, x0))))"]),
        ),
        (
            "CartPole-v1",
            team(&["sub(mul(sin(x2), 3.5), div(x3, if(x0, x1, -0.25)))"]),
        ),
        (
            "Acrobot-v1",
            team(&["div(x4, x5)", "if(x1, log(x4), exp(x5))", "mul(sin(x0), add(x4, 1e-5))"]),
        ),
    ];
    for (id, team) in cases {
        let env = envs::make(id).unwrap().spec().clone();
        let shape = Shape::of(&env);
        let program = Genome::compile(&team, &shape).unwrap();
        let formula = team.formula(&env.obs_names, &env.action, shape.kind);
        let x = Exportable::from_program(program, env, formula).unwrap();
        let obs = check::observations(&x, 3000);
        check_identical(&x, &obs, id);
    }
}

#[test]
fn linear_programs_with_chained_comparisons_compute_the_vms_action() {
    let ins = |op, dst, a, b| Instruction { op, dst, a, b };
    // Pendulum: calc r0..r2, inputs 3..5 (cos_theta, sin_theta, theta_dot), constants 6 (0.5), 7 (-3), 8 (1e-4).
    let p = LinearProgram {
        calc: 3,
        outputs: 1,
        inputs: 3,
        constants: vec![0.5, -3.0, 1e-4],
        code: vec![
            ins(Op::Mul, 0, 5, 7),
            ins(Op::IfGt, 0, 4, 6),
            ins(Op::IfLt, 0, 5, 6),
            ins(Op::Add, 0, 0, 3),
            ins(Op::Div, 1, 4, 8),
            ins(Op::IfLt, 0, 1, 0),
            ins(Op::Sub, 0, 0, 1),
            ins(Op::Exp, 2, 5, 0),
            ins(Op::Log, 1, 2, 0),
            ins(Op::Sin, 2, 1, 0),
            ins(Op::Add, 0, 0, 2),
        ],
    };
    let env = envs::make("Pendulum-v1").unwrap().spec().clone();
    let shape = Shape::of(&env);
    let program = Genome::compile(&p, &shape).unwrap();
    assert!(
        program
            .code
            .iter()
            .filter(|i| matches!(i, Instr::SkipUnless { .. }))
            .count()
            == 3,
        "{program:?}"
    );
    let x = Exportable::from_program(program, env, "linear".to_string()).unwrap();
    let obs = check::observations(&x, 3000);
    check_identical(&x, &obs, "linear");
}

#[test]
fn a_tampered_export_fails_the_check_in_every_language() {
    // theta_dot / theta on CartPole, so the special observations put exactly 1e-4 in the divisor.
    let env = envs::make("CartPole-v1").unwrap().spec().clone();
    let team = Team {
        trees: vec!["add(div(x3, x2), -0.5)".parse::<Tree>().unwrap()],
    };
    let shape = Shape::of(&env);
    let x = Exportable::from_program(Genome::compile(&team, &shape).unwrap(), env, "t".to_string()).unwrap();
    let obs = check::observations(&x, 500);
    let tampers = [
        (Lang::Python, "if abs(b) > 1e-4", "if abs(b) >= 1e-4"),
        (Lang::C, "fabs(b) > 1e-4", "fabs(b) >= 1e-4"),
        (Lang::Rust, "b.abs() > 1e-4", "b.abs() >= 1e-4"),
    ];
    for (lang, from, to) in tampers {
        let code = export::export(&x, lang).unwrap();
        assert_eq!(code.matches(from).count(), 1, "{code}");
        for (_, outcome) in outcomes(&x, &obs, "tampered", Some((lang, code.replace(from, to)))) {
            match outcome {
                Outcome::Mismatch { observation, .. } => {
                    assert!(observation.contains(&1e-4), "{lang}: {observation:?}")
                }
                other => panic!("{lang}: a tampered file passed or failed otherwise: {other}"),
            }
        }
    }
}
