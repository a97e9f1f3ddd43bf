//! VM speed: ns per policy call for random valid programs of 8, 16, 32 and 64 instructions, mixed as GP
//! evolves them for classic control (mostly add/sub/mul/div, some select, skips, loads and sign ops). Throughput is
//! reported in instructions, so criterion's "elem/s" is instructions per second (ns per instruction is its
//! inverse). Run with `cargo bench -p gprl-worker --bench vm`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use gprl_core::bytecode::{ActionKind, BinOp, Cmp, Instr, Limits, Program, UnOp, Vm};
use gprl_core::rng::{PortableRng, below, normal, rng_from_seed, uniform};

/// Inputs of the benchmarked programs (CartPole-sized observations plus a few).
const N_INPUTS: u16 = 6;
/// Registers of the benchmarked programs.
const N_REGS: u8 = 8;
/// Distinct observation vectors cycled through, so branches see varying data.
const N_OBS: usize = 64;

/// One random instruction with GP's typical mix.
fn random_instr(rng: &mut PortableRng) -> Instr {
    let reg = |rng: &mut PortableRng| below(rng, u64::from(N_REGS)) as u8;
    match below(rng, 100) {
        0..=14 => Instr::LoadInput {
            dst: reg(rng),
            input: below(rng, u64::from(N_INPUTS)) as u16,
        },
        15..=21 => Instr::LoadConst {
            dst: reg(rng),
            value: uniform(rng, -5.0, 5.0),
        },
        22..=79 => {
            let op = [BinOp::Add, BinOp::Sub, BinOp::Mul, BinOp::Div, BinOp::Max, BinOp::Gt][below(rng, 6) as usize];
            Instr::Binary {
                op,
                dst: reg(rng),
                a: reg(rng),
                b: reg(rng),
            }
        }
        80..=87 => Instr::Select {
            dst: reg(rng),
            cond: reg(rng),
            a: reg(rng),
            b: reg(rng),
        },
        88..=93 => Instr::SkipUnless {
            cmp: if below(rng, 2) == 0 { Cmp::Gt } else { Cmp::Lt },
            a: reg(rng),
            b: reg(rng),
        },
        _ => {
            // Sign ops only: libm calls (tanh, exp, ...) cost 10-20 ns each and are not in the classic-control
            // function set {+, -, *, /, if}; they would measure libm, not the VM.
            let op = [UnOp::Neg, UnOp::Abs][below(rng, 2) as usize];
            Instr::Unary {
                op,
                dst: reg(rng),
                a: reg(rng),
            }
        }
    }
}

/// A random valid program of `len` instructions.
fn random_program(rng: &mut PortableRng, len: usize) -> Program {
    let p = Program {
        n_inputs: N_INPUTS,
        n_regs: N_REGS,
        action: ActionKind::Continuous,
        outputs: vec![0],
        code: (0..len).map(|_| random_instr(rng)).collect(),
    };
    p.validate(&Limits::default()).expect("generated programs are valid");
    p
}

fn bench_vm(c: &mut Criterion) {
    let mut rng = rng_from_seed(2024);
    let observations: Vec<Vec<f64>> = (0..N_OBS)
        .map(|_| (0..N_INPUTS).map(|_| normal(&mut rng)).collect())
        .collect();
    let mut group = c.benchmark_group("vm_eval");
    for len in [8usize, 16, 32, 64] {
        // Several programs per size, so one lucky program does not set the figure.
        let vms: Vec<Vm> = (0..16).map(|_| Vm::new(&random_program(&mut rng, len))).collect();
        group.throughput(Throughput::Elements(len as u64));
        group.bench_with_input(BenchmarkId::from_parameter(len), &len, |b, _| {
            let mut vms = vms.clone();
            let mut out = [0.0];
            let (mut k, mut which) = (0usize, 0usize);
            b.iter(|| {
                // Switch programs every 256 calls, as episodes do, so the branch predictor sees
                // each program for a while but not forever. (Counters, not `%` by the program count: a
                // 64-bit division would cost as much as a few instructions of the program measured.)
                vms[which].eval(std::hint::black_box(&observations[k % N_OBS]), &mut out);
                k = k.wrapping_add(1);
                if k % 256 == 0 {
                    which = if which + 1 == vms.len() { 0 } else { which + 1 };
                }
                std::hint::black_box(out[0])
            });
        });
    }
    group.finish();
}

criterion_group!(benches, bench_vm);
criterion_main!(benches);
