//! PLACEHOLDER (being written): the VM.
use super::*;
pub struct Vm { pub prog: Program }
impl Vm {
    pub fn new(program: &Program) -> Vm { Vm { prog: program.clone() } }
    pub fn n_outputs(&self) -> usize { self.prog.outputs.len() }
    pub fn action_kind(&self) -> ActionKind { self.prog.action }
    pub fn eval(&mut self, _inputs: &[f64], _outputs: &mut [f64]) { todo!() }
}
