//! Fuzz target: any bytes through the decoder. Decoding must never panic; whatever decodes must re-encode
//! to the same bytes, pass `Program::validate`, disassemble, and run in the VM without panicking.
#![no_main]

use gprl_core::bytecode::{Limits, Program, Vm, disassemble};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let limits = Limits::default();
    if let Ok(program) = Program::decode(bytes, &limits) {
        assert_eq!(program.encode(), bytes, "decoding is not canonical");
        assert_eq!(program.validate(&limits), Ok(()), "decoded program fails validation");
        let _ = disassemble(&program, None);
        let mut vm = Vm::new(&program);
        let inputs = vec![0.5; usize::from(program.n_inputs)];
        let mut outputs = vec![0.0; vm.n_outputs()];
        vm.eval(&inputs, &mut outputs);
    }
});
