//! Behaviour of the bytecode decoder, validator, VM and environment fit: property tests (decoding never
//! panics, valid programs round-trip, decode and validate agree, the VM matches a reference interpreter),
//! typed errors with useful messages, and an allocation-counting check that `Vm::eval` never allocates.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use gprl_core::bytecode::validate::check_env_fit;
use gprl_core::bytecode::{ActionKind, BinOp, BytecodeError, Cmp, Instr, Limits, Program, UnOp, Vm};
use gprl_core::envs::{ActionSpace, EnvSpec};
use proptest::prelude::*;

// --- Allocation counting (per thread, so parallel tests do not disturb each other). ---

thread_local! {
    /// Allocations made by this thread so far.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// The system allocator, counting allocations per thread.
struct CountingAllocator;

fn count_allocation() {
    // `try_with`: during thread teardown the slot may be gone; such allocations are not ours to count.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so `System`'s guarantees
// hold; the counter is a const-initialised thread-local `Cell` without a destructor, which never allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        // SAFETY: forwarded unchanged (see the impl's comment).
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

// --- Strategies. ---

/// An instruction whose registers lie below `n_regs + slack` and inputs below `n_inputs + slack` (slack 0
/// gives valid instructions); constants are any bit pattern when `any_const`, else finite.
fn instr(n_regs: u8, n_inputs: u16, slack: u8, any_const: bool) -> impl Strategy<Value = Instr> {
    let hi = n_regs.saturating_add(slack).max(1);
    let r = move || 0..hi;
    let inputs_hi = n_inputs.saturating_add(u16::from(slack)).max(1);
    let konst = any::<u64>()
        .prop_map(f64::from_bits)
        .prop_filter("finite", move |v| any_const || v.is_finite());
    prop_oneof![
        (r(), 0..inputs_hi).prop_map(|(dst, input)| Instr::LoadInput { dst, input }),
        (r(), konst).prop_map(|(dst, value)| Instr::LoadConst { dst, value }),
        (r(), r()).prop_map(|(dst, a)| Instr::Mov { dst, a }),
        (0..UnOp::ALL.len(), r(), r()).prop_map(|(k, dst, a)| Instr::Unary {
            op: UnOp::ALL[k],
            dst,
            a
        }),
        (0..BinOp::ALL.len(), r(), r(), r()).prop_map(|(k, dst, a, b)| Instr::Binary {
            op: BinOp::ALL[k],
            dst,
            a,
            b
        }),
        (r(), r(), r(), r()).prop_map(|(dst, cond, a, b)| Instr::Select { dst, cond, a, b }),
        (any::<bool>(), r(), r()).prop_map(|(gt, a, b)| Instr::SkipUnless {
            cmp: if gt { Cmp::Gt } else { Cmp::Lt },
            a,
            b
        }),
    ]
}

/// A program; with `slack == 0 && !any_const` a valid one.
fn program(slack: u8, any_const: bool) -> impl Strategy<Value = Program> {
    (1u16..8, 1u8..16, 0u8..3).prop_flat_map(move |(n_inputs, n_regs, kind)| {
        let action = ActionKind::from_byte(kind).expect("0..3 are kinds");
        let n_out = if action == ActionKind::Discrete2 {
            1..2usize
        } else {
            1..5usize
        };
        let out_hi = n_regs.saturating_add(slack);
        (
            proptest::collection::vec(0..out_hi, n_out),
            proptest::collection::vec(instr(n_regs, n_inputs, slack, any_const), 0..48),
        )
            .prop_map(move |(outputs, code)| Program {
                n_inputs,
                n_regs,
                action,
                outputs,
                code,
            })
    })
}

fn valid_program() -> impl Strategy<Value = Program> {
    program(0, false)
}

/// A reference interpreter over the `Instr` enum, written straight from `docs/bytecode.md`.
fn reference_eval(p: &Program, inputs: &[f64]) -> Vec<f64> {
    let mut r = vec![0.0f64; usize::from(p.n_regs)];
    let mut pc = 0;
    while pc < p.code.len() {
        let ins = p.code[pc];
        pc += 1;
        match ins {
            Instr::LoadInput { dst, input } => r[dst as usize] = inputs[input as usize],
            Instr::LoadConst { dst, value } => r[dst as usize] = value,
            Instr::Mov { dst, a } => r[dst as usize] = r[a as usize],
            Instr::Unary { op, dst, a } => {
                let x = r[a as usize];
                r[dst as usize] = match op {
                    UnOp::Neg => -x,
                    UnOp::Abs => x.abs(),
                    UnOp::Exp => {
                        if x.abs() < 32.0 {
                            x.exp()
                        } else {
                            100000.0
                        }
                    }
                    UnOp::Log => {
                        if x.abs() > 1e-5 {
                            x.abs().ln()
                        } else {
                            10000.0
                        }
                    }
                    UnOp::Sin => x.sin(),
                    UnOp::Cos => x.cos(),
                    UnOp::Tanh => x.tanh(),
                };
            }
            Instr::Binary { op, dst, a, b } => {
                let (x, y) = (r[a as usize], r[b as usize]);
                r[dst as usize] = match op {
                    BinOp::Add => x + y,
                    BinOp::Sub => x - y,
                    BinOp::Mul => x * y,
                    BinOp::Div => {
                        if y.abs() > 1e-4 {
                            x / y
                        } else {
                            10000.0
                        }
                    }
                    BinOp::Min => {
                        if x < y {
                            x
                        } else {
                            y
                        }
                    }
                    BinOp::Max => {
                        if x > y {
                            x
                        } else {
                            y
                        }
                    }
                    BinOp::Gt => f64::from(u8::from(x > y)),
                    BinOp::Lt => f64::from(u8::from(x < y)),
                };
            }
            Instr::Select { dst, cond, a, b } => {
                r[dst as usize] = if r[cond as usize] > 0.0 {
                    r[a as usize]
                } else {
                    r[b as usize]
                }
            }
            Instr::SkipUnless { cmp, a, b } => {
                let holds = match cmp {
                    Cmp::Gt => r[a as usize] > r[b as usize],
                    Cmp::Lt => r[a as usize] < r[b as usize],
                };
                if !holds {
                    pc += 1;
                }
            }
        }
    }
    p.outputs.iter().map(|&o| r[o as usize]).collect()
}

/// An input: any bit pattern, or (half the time) a value at a protected operator's edge.
fn input_value() -> impl Strategy<Value = f64> {
    const EDGES: [f64; 12] = [
        0.0,
        -0.0,
        1.0,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1e-4,
        -1e-4,
        1e-5,
        32.0,
        -32.0,
        0.5,
    ];
    prop_oneof![
        any::<u64>().prop_map(f64::from_bits),
        proptest::sample::select(&EDGES[..])
    ]
}

fn same(a: f64, b: f64) -> bool {
    (a.is_nan() && b.is_nan()) || a.to_bits() == b.to_bits()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = Program::decode(&bytes, &Limits::default());
    }

    #[test]
    fn random_bytes_after_a_good_header_never_panic(
        n_inputs in 0u16..4, n_regs in 0u8..6, kind in 0u8..4, tail in proptest::collection::vec(any::<u8>(), 0..120)
    ) {
        let mut bytes = b"GPBC\x01".to_vec();
        bytes.extend_from_slice(&n_inputs.to_le_bytes());
        bytes.extend_from_slice(&[n_regs, kind]);
        bytes.extend_from_slice(&tail);
        if let Ok(p) = Program::decode(&bytes, &Limits::default()) {
            prop_assert_eq!(p.encode(), bytes);
        }
    }

    #[test]
    fn valid_programs_round_trip(p in valid_program()) {
        prop_assert_eq!(p.validate(&Limits::default()), Ok(()));
        let bytes = p.encode();
        prop_assert_eq!(Program::decode(&bytes, &Limits::default()), Ok(p));
    }

    #[test]
    fn mutated_programs_never_panic_and_decode_canonically(
        p in valid_program(),
        edits in proptest::collection::vec((0u8..4, any::<usize>(), any::<u8>()), 1..4),
    ) {
        let mut bytes = p.encode();
        for (kind, at, byte) in edits {
            let at = at % (bytes.len() + 1);
            match kind {
                0 if at < bytes.len() => bytes[at] = byte,
                1 => bytes.insert(at, byte),
                2 if at < bytes.len() => { bytes.remove(at); }
                _ => bytes.truncate(at),
            }
        }
        if let Ok(q) = Program::decode(&bytes, &Limits::default()) {
            // Decoding is injective: whatever decodes re-encodes to the same bytes, and runs.
            prop_assert_eq!(q.encode(), bytes);
            let mut vm = Vm::new(&q);
            let mut out = vec![0.0; vm.n_outputs()];
            vm.eval(&vec![0.5; usize::from(q.n_inputs)], &mut out);
        }
    }

    #[test]
    fn decode_and_validate_report_the_same_first_error(p in program(2, true)) {
        let limits = Limits { max_instructions: 40, max_inputs: 6 };
        let from_struct = p.validate(&limits);
        let from_bytes = Program::decode(&p.encode(), &limits).map(|_| ());
        prop_assert_eq!(from_struct, from_bytes);
    }

    #[test]
    fn vm_matches_the_reference_interpreter(
        p in valid_program(),
        inputs in proptest::collection::vec(input_value(), 8),
        earlier in proptest::collection::vec(input_value(), 8),
    ) {
        let n = usize::from(p.n_inputs);
        let mut vm = Vm::new(&p);
        let mut out = vec![0.0; vm.n_outputs()];
        // A call on other inputs first: nothing it leaves in the registers may leak into the next call.
        for inputs in [&earlier[..n], &inputs[..n]] {
            vm.eval(inputs, &mut out);
            let expected = reference_eval(&p, inputs);
            for (g, e) in out.iter().zip(&expected) {
                prop_assert!(same(*g, *e), "got {:?}, expected {:?}", out, expected);
            }
        }
    }
}

// --- Errors. ---

fn header(n_inputs: u16, n_regs: u8, action: u8, outputs: &[u8], n_instr: u32) -> Vec<u8> {
    let mut b = b"GPBC\x01".to_vec();
    b.extend_from_slice(&n_inputs.to_le_bytes());
    b.extend_from_slice(&[n_regs, action, outputs.len() as u8]);
    b.extend_from_slice(outputs);
    b.extend_from_slice(&n_instr.to_le_bytes());
    b
}

fn decode_err(bytes: &[u8]) -> BytecodeError {
    Program::decode(bytes, &Limits::default()).expect_err("must not decode")
}

#[test]
fn errors_name_the_instruction_offset_and_problem() {
    // Header: magic 4 + version 1 + n_inputs 2 + n_regs 1 + kind 1 + n_outputs 1 + 1 output + n_instr 4 = 15.
    let mut b = header(1, 2, 0, &[0], 2);
    b.extend_from_slice(&[0x20, 0, 0, 0x99]);
    let e = decode_err(&b);
    assert_eq!(
        e,
        BytecodeError::UnknownOpcode {
            index: 1,
            offset: 18,
            opcode: 0x99
        }
    );
    assert_eq!(e.to_string(), "unknown opcode 0x99 for instruction 1 at byte 18");

    let mut b = header(1, 2, 0, &[0], 1);
    b.extend_from_slice(&[0x30, 0, 1, 7, 0]);
    let e = decode_err(&b);
    assert_eq!(
        e,
        BytecodeError::RegisterOutOfRange {
            index: 0,
            operand: "a",
            reg: 7,
            n_regs: 2
        }
    );
    assert!(
        e.to_string().contains("instruction 0: operand a names register r7"),
        "{e}"
    );

    let mut b = header(1, 2, 0, &[0], 1);
    b.extend_from_slice(&[0x02, 0, 1, 2]);
    let e = decode_err(&b);
    assert_eq!(
        e,
        BytecodeError::TruncatedInstruction {
            index: 0,
            offset: 16,
            what: "operands",
            needed: 9,
            available: 3
        }
    );
    assert_eq!(e.kind(), "truncated");

    let e = decode_err(&b"GPBC\x01\x01"[..]);
    assert_eq!(
        e,
        BytecodeError::Truncated {
            offset: 5,
            what: "n_inputs",
            needed: 2,
            available: 1
        }
    );
    assert!(e.to_string().contains("at byte 5 reading n_inputs"), "{e}");

    let mut b = header(3, 2, 0, &[0], 1);
    b.extend_from_slice(&[0x01, 0, 3, 0]);
    assert_eq!(
        decode_err(&b),
        BytecodeError::InputOutOfRange {
            index: 0,
            input: 3,
            n_inputs: 3
        }
    );

    let mut b = header(1, 2, 0, &[0], 0);
    b.push(0);
    assert_eq!(decode_err(&b), BytecodeError::TrailingBytes { offset: 15, count: 1 });
}

#[test]
fn limits_are_configurable_and_counts_never_drive_allocation() {
    let mut b = header(1, 1, 0, &[0], 3);
    for _ in 0..3 {
        b.extend_from_slice(&[0x20, 0, 0]);
    }
    let tight = Limits {
        max_instructions: 2,
        ..Limits::default()
    };
    assert_eq!(
        Program::decode(&b, &tight),
        Err(BytecodeError::TooManyInstructions { count: 3, max: 2 })
    );
    assert!(Program::decode(&b, &Limits::default()).is_ok());
    // With no instruction limit at all, a count of u32::MAX on a short buffer is a truncation, found without
    // reserving room for four billion instructions.
    let unlimited = Limits {
        max_instructions: usize::MAX,
        max_inputs: usize::MAX,
    };
    let before = allocations();
    let e = Program::decode(&header(1, 1, 0, &[0], u32::MAX), &unlimited).expect_err("truncated");
    assert_eq!(e.kind(), "truncated");
    assert!(
        allocations() - before < 8,
        "decode allocated {} times",
        allocations() - before
    );
    let e = Program::decode(&header(2000, 1, 0, &[0], 0), &Limits::default()).expect_err("too many inputs");
    assert_eq!(
        e,
        BytecodeError::TooManyInputs {
            n_inputs: 2000,
            max: 1024
        }
    );
}

#[test]
fn validate_rejects_what_the_wire_cannot_hold() {
    let p = Program {
        n_inputs: 1,
        n_regs: 1,
        action: ActionKind::DiscreteN,
        outputs: vec![0; 256],
        code: vec![],
    };
    assert_eq!(
        p.validate(&Limits::default()),
        Err(BytecodeError::TooManyOutputs { count: 256 })
    );
    let p = Program {
        n_inputs: 1,
        n_regs: 1,
        action: ActionKind::Continuous,
        outputs: vec![0],
        code: vec![Instr::LoadConst {
            dst: 0,
            value: f64::INFINITY,
        }],
    };
    assert_eq!(
        p.validate(&Limits::default()),
        Err(BytecodeError::NonFiniteConstant {
            index: 0,
            bits: f64::INFINITY.to_bits()
        })
    );
}

// --- Environment fit. ---

fn spec(id: &str, n_obs: usize, action: ActionSpace) -> EnvSpec {
    EnvSpec {
        id: id.to_string(),
        implementation: "gprl-native".to_string(),
        version: "test".to_string(),
        obs_names: (0..n_obs).map(|i| format!("o{i}")).collect(),
        action,
        max_episode_steps: 10,
    }
}

fn discrete(n: u32) -> ActionSpace {
    ActionSpace::Discrete {
        n,
        names: (0..n).map(|i| format!("a{i}")).collect(),
    }
}

fn boxed(dim: usize) -> ActionSpace {
    ActionSpace::Box {
        low: vec![-1.0; dim],
        high: vec![1.0; dim],
        names: (0..dim).map(|i| format!("u{i}")).collect(),
    }
}

fn shaped(n_inputs: u16, action: ActionKind, n_outputs: usize) -> Program {
    Program {
        n_inputs,
        n_regs: 1,
        action,
        outputs: vec![0; n_outputs],
        code: vec![],
    }
}

#[test]
fn env_fit_accepts_matching_programs() {
    let cartpole = spec("CartPole-v1", 4, discrete(2));
    let mountain_car = spec("MountainCar-v0", 2, discrete(3));
    let pendulum = spec("Pendulum-v1", 3, boxed(1));
    assert_eq!(check_env_fit(&shaped(4, ActionKind::Discrete2, 1), &cartpole), Ok(()));
    assert_eq!(check_env_fit(&shaped(4, ActionKind::DiscreteN, 2), &cartpole), Ok(()));
    assert_eq!(
        check_env_fit(&shaped(2, ActionKind::DiscreteN, 3), &mountain_car),
        Ok(())
    );
    assert_eq!(check_env_fit(&shaped(3, ActionKind::Continuous, 1), &pendulum), Ok(()));
}

#[test]
fn env_fit_names_what_does_not_fit() {
    let cartpole = spec("CartPole-v1", 4, discrete(2));
    let mountain_car = spec("MountainCar-v0", 2, discrete(3));
    let pendulum = spec("Pendulum-v1", 3, boxed(1));

    let e = check_env_fit(&shaped(3, ActionKind::Discrete2, 1), &cartpole).unwrap_err();
    assert_eq!(e.kind(), "input_count_mismatch");
    assert_eq!(
        e.to_string(),
        "program has 3 inputs, but environment CartPole-v1 (gprl-native test) has 4 observation dimensions"
    );

    let e = check_env_fit(&shaped(4, ActionKind::Continuous, 1), &cartpole).unwrap_err();
    assert_eq!(e.kind(), "action_kind_mismatch");
    assert!(
        e.to_string()
            .contains("continuous program cannot drive environment CartPole-v1"),
        "{e}"
    );

    let e = check_env_fit(&shaped(2, ActionKind::Discrete2, 1), &mountain_car).unwrap_err();
    assert_eq!(e.kind(), "action_kind_mismatch");
    assert!(e.to_string().contains("discrete with 3 actions"), "{e}");

    let e = check_env_fit(&shaped(2, ActionKind::DiscreteN, 2), &mountain_car).unwrap_err();
    assert_eq!(e.kind(), "output_count_mismatch");
    assert!(
        e.to_string().contains("has 2 outputs") && e.to_string().contains("needs 3"),
        "{e}"
    );

    let e = check_env_fit(&shaped(3, ActionKind::DiscreteN, 1), &pendulum).unwrap_err();
    assert_eq!(e.kind(), "action_kind_mismatch");
    let e = check_env_fit(&shaped(3, ActionKind::Continuous, 2), &pendulum).unwrap_err();
    assert_eq!(e.kind(), "output_count_mismatch");
}

// --- The VM. ---

#[test]
fn eval_does_not_allocate() {
    let p = Program {
        n_inputs: 2,
        n_regs: 4,
        action: ActionKind::Continuous,
        outputs: vec![3, 2],
        code: vec![
            Instr::LoadInput { dst: 0, input: 0 },
            Instr::LoadInput { dst: 1, input: 1 },
            Instr::Binary {
                op: BinOp::Div,
                dst: 2,
                a: 0,
                b: 1,
            },
            Instr::Unary {
                op: UnOp::Exp,
                dst: 3,
                a: 2,
            },
            Instr::SkipUnless {
                cmp: Cmp::Gt,
                a: 0,
                b: 1,
            },
            Instr::Select {
                dst: 3,
                cond: 0,
                a: 1,
                b: 2,
            },
        ],
    };
    let mut vm = Vm::new(&p);
    let inputs = [0.3, -1.7];
    let mut out = [0.0; 2];
    let before = allocations();
    for k in 0..1000 {
        vm.eval(&inputs, &mut out);
        std::hint::black_box((k, &out));
    }
    assert_eq!(allocations() - before, 0, "eval allocated");
    // The counter does see this thread's allocations (so the zero above is meaningful).
    let v = std::hint::black_box(vec![1u8; 10]);
    assert!(allocations() > before, "allocation counter is blind");
    drop(v);
}

#[test]
fn vm_reports_its_shape() {
    let p = shaped(3, ActionKind::DiscreteN, 4);
    let vm = Vm::new(&p);
    assert_eq!(
        (vm.n_inputs(), vm.n_outputs(), vm.action_kind()),
        (3, 4, ActionKind::DiscreteN)
    );
}
