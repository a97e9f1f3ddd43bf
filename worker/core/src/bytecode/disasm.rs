//! The human-readable form of a program: a header (inputs, registers, action, outputs) and one instruction
//! per line, e.g. `  3: r2 = div r0, r1`. Inputs print as `in[2]`, or by name when a name table (an
//! environment's observation names) is given.

use std::fmt::Write;

use super::{Cmp, Instr, Program};

/// The text of `program`, one instruction per line after a `;`-commented header. `names[i]` names input
/// `i`; inputs beyond the table (or all of them, without one) print as `in[i]`.
pub fn disassemble(program: &Program, names: Option<&[String]>) -> String {
    let names = names.unwrap_or(&[]);
    let input = |i: u16| match names.get(usize::from(i)) {
        Some(name) => name.clone(),
        None => format!("in[{i}]"),
    };
    let mut s = String::new();
    // Writing to a String cannot fail; the results are ignored on that ground.
    let _ = writeln!(s, "; gprl bytecode v{}", super::FORMAT_VERSION);
    let inputs: Vec<String> = (0..program.n_inputs).map(input).collect();
    let _ = writeln!(s, "; inputs: {} ({})", program.n_inputs, inputs.join(", "));
    let _ = writeln!(s, "; registers: {}", program.n_regs);
    let _ = writeln!(s, "; action: {}", program.action);
    let outputs: Vec<String> = program.outputs.iter().map(|r| format!("r{r}")).collect();
    let _ = writeln!(s, "; outputs: {}", outputs.join(", "));
    let _ = writeln!(s, "; instructions: {}", program.code.len());
    let width = program.code.len().saturating_sub(1).to_string().len().max(3);
    for (i, ins) in program.code.iter().enumerate() {
        let _ = write!(s, "{i:>width$}: ");
        let _ = match *ins {
            Instr::LoadInput { dst, input: k } => writeln!(s, "r{dst} = {}", input(k)),
            // `{:?}` prints the shortest text that reads back to the same f64, with a decimal point.
            Instr::LoadConst { dst, value } => writeln!(s, "r{dst} = const {value:?}"),
            Instr::Mov { dst, a } => writeln!(s, "r{dst} = r{a}"),
            Instr::Unary { op, dst, a } => writeln!(s, "r{dst} = {} r{a}", op.mnemonic()),
            Instr::Binary { op, dst, a, b } => writeln!(s, "r{dst} = {} r{a}, r{b}", op.mnemonic()),
            Instr::Select { dst, cond, a, b } => writeln!(s, "r{dst} = select r{cond}, r{a}, r{b}"),
            Instr::SkipUnless { cmp, a, b } => {
                let sym = match cmp {
                    Cmp::Gt => ">",
                    Cmp::Lt => "<",
                };
                writeln!(s, "skip next unless r{a} {sym} r{b}")
            }
        };
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bytecode::{ActionKind, BinOp, UnOp};

    #[test]
    fn prints_header_and_one_line_per_instruction() {
        let p = Program {
            n_inputs: 2,
            n_regs: 3,
            action: ActionKind::Discrete2,
            outputs: vec![2],
            code: vec![
                Instr::LoadInput { dst: 0, input: 1 },
                Instr::LoadConst { dst: 1, value: 0.5 },
                Instr::Binary {
                    op: BinOp::Div,
                    dst: 2,
                    a: 0,
                    b: 1,
                },
                Instr::Unary {
                    op: UnOp::Tanh,
                    dst: 2,
                    a: 2,
                },
                Instr::SkipUnless {
                    cmp: Cmp::Lt,
                    a: 0,
                    b: 1,
                },
                Instr::Select {
                    dst: 2,
                    cond: 0,
                    a: 1,
                    b: 2,
                },
                Instr::Mov { dst: 0, a: 2 },
            ],
        };
        let names = vec!["x".to_string(), "theta_dot".to_string()];
        let text = disassemble(&p, Some(&names));
        let expected = "\
; gprl bytecode v1
; inputs: 2 (x, theta_dot)
; registers: 3
; action: discrete-2
; outputs: r2
; instructions: 7
  0: r0 = theta_dot
  1: r1 = const 0.5
  2: r2 = div r0, r1
  3: r2 = tanh r2
  4: skip next unless r0 < r1
  5: r2 = select r0, r1, r2
  6: r0 = r2
";
        assert_eq!(text, expected);
        let plain = disassemble(&p, None);
        assert!(plain.contains("  0: r0 = in[1]\n"), "{plain}");
        assert!(plain.contains("; inputs: 2 (in[0], in[1])\n"), "{plain}");
    }
}
