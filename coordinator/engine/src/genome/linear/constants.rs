//! The constants of a linear program, as the constant tuning ([`crate::tune`]) sees them: the constant
//! registers that an effective instruction reads, by increasing register index. A constant no effective
//! instruction reads changes no action, so tuning it would spend episodes on nothing. Changing the values
//! keeps every instruction, so the complexity objective (effective instructions; registers cost nothing) is
//! unchanged.

use super::{LinearProgram, Register, operands};

impl LinearProgram {
    /// Indices (into [`LinearProgram::constants`]) of the constants an effective instruction reads, increasing.
    pub(crate) fn read_constants(&self) -> Vec<usize> {
        let eff = self.effective();
        let mut read: Vec<usize> = self
            .code
            .iter()
            .zip(&eff)
            .filter(|(_, e)| **e)
            .flat_map(|(ins, _)| operands(ins))
            .filter_map(|r| match self.register(r) {
                Register::Const(k) if k < self.constants.len() => Some(k),
                _ => None,
            })
            .collect();
        read.sort_unstable();
        read.dedup();
        read
    }

    /// The values of the constants an effective instruction reads ([`LinearProgram::read_constants`]' order).
    pub(crate) fn tunable_constants(&self) -> Vec<f64> {
        self.read_constants().into_iter().map(|k| self.constants[k]).collect()
    }

    /// The program with the read constants set to `values` (in [`LinearProgram::tunable_constants`]' order), or
    /// `None` when `values` has another length or a value that is not finite.
    pub(crate) fn with_tunable_constants(&self, values: &[f64]) -> Option<LinearProgram> {
        let read = self.read_constants();
        if values.len() != read.len() || !values.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut p = self.clone();
        for (&k, &v) in read.iter().zip(values) {
            p.constants[k] = v;
        }
        Some(p)
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Instruction, Op};
    use super::*;

    #[test]
    fn only_the_constants_effective_code_reads_are_tuned() {
        // Registers: calc 0..2, input 2, constants 3..6. r0 = in0 * c1; r1 = c2 + c0 (r1 is not an output: dead).
        let p = LinearProgram {
            calc: 2,
            outputs: 1,
            inputs: 1,
            constants: vec![1.0, 2.0, 3.0],
            code: vec![
                Instruction {
                    op: Op::Mul,
                    dst: 0,
                    a: 2,
                    b: 4,
                },
                Instruction {
                    op: Op::Add,
                    dst: 1,
                    a: 5,
                    b: 3,
                },
            ],
        };
        assert_eq!(p.read_constants(), vec![1]);
        assert_eq!(p.tunable_constants(), vec![2.0]);
        let tuned = p.with_tunable_constants(&[-0.5]).unwrap();
        assert_eq!(tuned.constants, vec![1.0, -0.5, 3.0]);
        assert_eq!(tuned.complexity(), p.complexity());
        assert_eq!(tuned.eval(&[4.0]), vec![-2.0]);
        assert!(p.with_tunable_constants(&[]).is_none());
        assert!(p.with_tunable_constants(&[f64::INFINITY]).is_none());
    }
}
