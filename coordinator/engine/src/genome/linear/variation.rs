//! Random linear programs and their variation, as in the linear GP of Videau et al., "Multi-Objective Genetic
//! Programming for Explainable Reinforcement Learning" (EuroGP 2022; rates in [`super::LinearConfig`]'s
//! defaults): a mutation is one
//! macro step (delete an instruction, insert a random one, or swap two, by the weights `p_delete`,
//! `p_insert`, `p_swap`), then with probability `p_micro` a micro step on one instruction (a register, the
//! operation, or a constant it reads, a third of the time each); crossover exchanges segments. Every operator
//! keeps a program valid for the shape it was made for (registers in range, constants finite).

use gprl_core::rng::{PortableRng, below, normal, unit_f64};

use super::{Instruction, LinearConfig, LinearProgram, Op, Register, operands};
use crate::genome::shape::Shape;

/// A uniformly random instruction for `p`'s layout: operation from the set, destination among the calculation
/// registers, operands among all registers.
pub(crate) fn random_instruction(p: &LinearProgram, cfg: &LinearConfig, rng: &mut PortableRng) -> Instruction {
    let ops = Op::set(cfg.function_set);
    let n = p.n_registers() as u64;
    Instruction {
        op: ops[below(rng, ops.len() as u64) as usize],
        dst: below(rng, u64::from(p.calc)) as u8,
        a: below(rng, n) as u16,
        b: below(rng, n) as u16,
    }
}

/// A random program for `shape`: constants 1, 2, …, n, length uniform in `[init_length_min, init_length_max]`.
pub fn random_program(shape: &Shape, cfg: &LinearConfig, rng: &mut PortableRng) -> LinearProgram {
    let mut p = LinearProgram {
        // Validated: calc_registers ≤ 128 and n_outputs ≤ 255 (the bytecode's output count).
        calc: cfg.calc_for(shape.n_outputs).min(255) as u8,
        outputs: shape.n_outputs as u8,
        inputs: shape.n_inputs as u16,
        constants: (1..=cfg.constants).map(|c| c as f64).collect(),
        code: Vec::new(),
    };
    let span = (cfg.init_length_max - cfg.init_length_min + 1) as u64;
    let len = cfg.init_length_min + below(rng, span) as usize;
    for _ in 0..len {
        let ins = random_instruction(&p, cfg, rng);
        p.code.push(ins);
    }
    p
}

/// A mutant of `p`: one macro step, then possibly a micro step (see the module doc). A deletion from a
/// one-instruction program inserts instead (a policy keeps at least one instruction), an insertion into a
/// program of `max_length` deletes instead, and a swap needs two instructions (else it is a micro step).
pub fn mutate(p: &LinearProgram, cfg: &LinearConfig, rng: &mut PortableRng) -> LinearProgram {
    let mut child = p.clone();
    let total = cfg.p_delete + cfg.p_insert + cfg.p_swap;
    let r = unit_f64(rng) * total;
    let len = child.code.len();
    if r < cfg.p_delete + cfg.p_insert {
        let delete = if r < cfg.p_delete {
            len > 1
        } else {
            len >= cfg.max_length
        };
        if delete {
            child.code.remove(below(rng, len as u64) as usize);
        } else {
            let at = below(rng, len as u64 + 1) as usize;
            let ins = random_instruction(&child, cfg, rng);
            child.code.insert(at, ins);
        }
    } else if len >= 2 {
        let i = below(rng, len as u64) as usize;
        let j = below(rng, len as u64 - 1) as usize;
        let j = if j >= i { j + 1 } else { j };
        child.code.swap(i, j);
    } else {
        micro(&mut child, cfg, rng);
    }
    if unit_f64(rng) < cfg.p_micro {
        micro(&mut child, cfg, rng);
    }
    child
}

/// Changes one random instruction of `p`: one of its registers (the destination or an operand it reads),
/// its operation, or a constant it reads by `N(0, const_sigma)`. The constant is one the instruction reads,
/// or, when it reads none, one the effective code reads, or any: mutating a constant nothing reads would
/// change no policy.
pub fn micro(p: &mut LinearProgram, cfg: &LinearConfig, rng: &mut PortableRng) {
    if p.code.is_empty() {
        return;
    }
    let i = below(rng, p.code.len() as u64) as usize;
    let n = p.n_registers() as u64;
    match below(rng, 3) {
        0 => {
            let ins = &mut p.code[i];
            // The fields this instruction uses: a comparison has no destination, a unary operation no `b`.
            let mut fields: Vec<u8> = Vec::with_capacity(3);
            if !ins.op.is_branch() {
                fields.push(0);
            }
            fields.push(1);
            if ins.op.reads_b() {
                fields.push(2);
            }
            match fields[below(rng, fields.len() as u64) as usize] {
                0 => ins.dst = below(rng, u64::from(p.calc)) as u8,
                1 => ins.a = below(rng, n) as u16,
                _ => ins.b = below(rng, n) as u16,
            }
        }
        1 => {
            let ops = Op::set(cfg.function_set);
            p.code[i].op = ops[below(rng, ops.len() as u64) as usize];
        }
        _ => {
            let reads = |ins: &Instruction| -> Vec<usize> {
                operands(ins)
                    .filter_map(|r| match p.register(r) {
                        Register::Const(k) => Some(k),
                        _ => None,
                    })
                    .collect()
            };
            let mut candidates = reads(&p.code[i]);
            if candidates.is_empty() {
                let eff = p.effective();
                candidates = p
                    .code
                    .iter()
                    .zip(&eff)
                    .filter(|(_, e)| **e)
                    .flat_map(|(ins, _)| reads(ins))
                    .collect();
            }
            if candidates.is_empty() {
                candidates = (0..p.constants.len()).collect();
            }
            if candidates.is_empty() {
                return;
            }
            let k = candidates[below(rng, candidates.len() as u64) as usize];
            let moved = p.constants[k] + cfg.const_sigma * normal(rng);
            // A finite constant plus finite noise overflows only past ±1.8e308: keep the old value then.
            if moved.is_finite() {
                p.constants[k] = moved;
            }
        }
    }
}

/// Segment crossover: a child of `a` whose segment `a[i .. i+la]` is replaced by `b[j .. j+lb]` (starts and
/// lengths uniform, segments at least one instruction); the constants are `a`'s. When the child would be
/// longer than `max_length`, or either parent is empty, or their layouts differ, the child is `a`.
pub fn segment_crossover(
    a: &LinearProgram,
    b: &LinearProgram,
    cfg: &LinearConfig,
    rng: &mut PortableRng,
) -> LinearProgram {
    let same_layout = a.calc == b.calc && a.inputs == b.inputs && a.constants.len() == b.constants.len();
    if a.code.is_empty() || b.code.is_empty() || !same_layout {
        return a.clone();
    }
    let (i, la) = segment(a.code.len(), rng);
    let (j, lb) = segment(b.code.len(), rng);
    if a.code.len() - la + lb > cfg.max_length {
        return a.clone();
    }
    let mut child = a.clone();
    child.code.splice(i..i + la, b.code[j..j + lb].iter().copied());
    child
}

/// A random segment `(start, length)` of a sequence of `len > 0` items.
fn segment(len: usize, rng: &mut PortableRng) -> (usize, usize) {
    let start = below(rng, len as u64) as usize;
    let length = 1 + below(rng, (len - start) as u64) as usize;
    (start, length)
}
