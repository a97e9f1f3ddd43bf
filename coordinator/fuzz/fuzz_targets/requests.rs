//! Fuzz target: any bytes decoded as each request a worker can send (`RegisterRequest`, `WorkRequest`,
//! `PollRequest`) and put through the coordinator's conversion. Conversion must never panic; whatever it
//! accepts must be within the service's limits, and every text it keeps for logs must be printable.
#![no_main]

use gprl_coordinator::service::convert::{registration_from_wire, result_from_wire};
use gprl_proto::v1;
use libfuzzer_sys::fuzz_target;
use prost::Message;

fuzz_target!(|bytes: &[u8]| {
    if let Ok(req) = v1::RegisterRequest::decode(bytes)
        && let Ok(reg) = registration_from_wire(&req)
    {
        assert!(reg.name.chars().all(|c| !c.is_control()), "a control character reached the name");
        assert!(reg.name.chars().count() <= 129, "the name was not cut");
        assert!((1..=4096).contains(&reg.slots));
        assert!(!reg.envs.is_empty() && reg.envs.len() <= 256);
    }
    if let Ok(req) = v1::WorkRequest::decode(bytes) {
        for r in req.results {
            if let (_, Err(failure)) = result_from_wire(r) {
                assert!(failure.message.chars().all(|c| !c.is_control()));
            }
        }
    }
    if let Ok(req) = v1::PollRequest::decode(bytes) {
        for r in req.results {
            let _ = result_from_wire(r);
        }
    }
});
