//! PLACEHOLDER: disassembler.
