//! The two sides of the wire agree: what the Rust worker sends (`gprl_worker::remote::convert`) is what the
//! coordinator reads (`gprl_coordinator::service::convert`), for every native spec and every failure kind.

use gprl_coordinator::service::convert::{failure_kind_from_wire, spec_from_wire};
use gprl_core::FailureKind;
use gprl_core::envs::native_specs;
use gprl_worker::remote::convert::{kind_to_wire, spec_to_wire};

#[test]
fn every_native_spec_round_trips() {
    for spec in native_specs() {
        assert_eq!(spec_from_wire(&spec_to_wire(&spec)).expect("a valid spec"), spec);
    }
}

#[test]
fn every_failure_kind_round_trips_and_old_workers_strings_still_count() {
    let kinds = [
        FailureKind::Bytecode,
        FailureKind::Env,
        FailureKind::MissingProgram,
        FailureKind::Malformed,
        FailureKind::Internal,
    ];
    for kind in kinds {
        // The enum wins over whatever the deprecated string says.
        assert_eq!(failure_kind_from_wire(kind_to_wire(kind) as i32, "bogus"), kind);
        // A worker older than the enum sends only the string.
        assert_eq!(failure_kind_from_wire(0, kind.as_str()), kind);
    }
    assert_eq!(failure_kind_from_wire(0, "something new"), FailureKind::Internal);
    assert_eq!(failure_kind_from_wire(99, "env"), FailureKind::Internal);
}
