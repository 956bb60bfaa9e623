//! Operator requests: one request-reply exchange with the stage that owns the state
//! (`arm`, `hold`, `reset`, `disarm`, `mode` with the gate; `register` with registration),
//! the reply printed, a refusal exiting 1.
//!
//! `arm` names the registration it arms (`--registration ID`, the id `dynreg register` and
//! `dynreg status` print): the gate refuses when its newest target carries another one, so
//! a registration captured since the operator last looked is never armed unseen. Plain
//! `dynreg arm` arms nothing: it says which registration is in use and how to arm it.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::bail;
use dynreg_messages::service::{ControlService, Instance};
use dynreg_messages::{
    ControlOp, ControlReply, ControlRequest, GateMode, GateState, Reasons, ReplyCode,
};
use dynreg_runtime::{Ports, now_ns};

/// How long a request waits for its answer.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(3);

/// Exit code of a command line refused before anything was sent (the README's table).
const EXIT_USAGE: u8 = 2;

/// A registration id as printed (16 hex digits, `0x` optional); never 0.
pub fn parse_registration_id(text: &str) -> Result<u64, String> {
    let digits = text.strip_prefix("0x").unwrap_or(text);
    let valid =
        !digits.is_empty() && digits.len() <= 16 && digits.bytes().all(|b| b.is_ascii_hexdigit());
    match u64::from_str_radix(digits, 16) {
        Ok(0) => Err("0 is no registration (ids are the 16 hex digits `dynreg register` and `dynreg status` print)".into()),
        Ok(id) if valid => Ok(id),
        _ => Err(format!(
            "{text:?} is not a registration id: expected the 16 hex digits `dynreg register` and `dynreg status` print"
        )),
    }
}

/// How a registration id is printed everywhere (and typed back to `arm --registration`).
pub fn registration_text(id: u64) -> String {
    format!("{id:016x}")
}

/// Whether the stage carried the request out: its typed code says so (a server that sets
/// no code is judged by `accepted` alone; the two must agree otherwise).
pub fn accepted(reply: &ControlReply) -> bool {
    reply.accepted != 0 && ReplyCode::from_code(reply.code).is_none_or(|c| c.is_accepted())
}

/// One request-reply exchange with a stage. The request carries this process's pid and
/// uid, which the stage logs.
pub fn request(
    instance: &Instance,
    service: ControlService,
    op: ControlOp,
    arg: u32,
    registration_id: u64,
    timeout: Duration,
) -> anyhow::Result<ControlReply> {
    let ports = Ports::new(instance.clone(), &format!("cli-{}", std::process::id()))?;
    let client = ports.control_client(service)?;
    let reply = client.request(
        ControlRequest {
            arg,
            registration_id,
            ..ControlRequest::from_this_process(op, now_ns())
        },
        timeout,
    )?;
    Ok(reply)
}

/// Sends one operator request and prints the answer; a refusal exits 1.
pub fn control(
    instance: &Instance,
    service: ControlService,
    op: ControlOp,
    arg: u32,
) -> anyhow::Result<ExitCode> {
    let reply = request(instance, service, op, arg, 0, REQUEST_TIMEOUT)?;
    println!("{}", describe_reply(op, &reply, service));
    if matches!(op, ControlOp::Register | ControlOp::PlanStep)
        && accepted(&reply)
        && reply.registration_id != 0
    {
        println!(
            "arm it with: dynreg arm --registration {}",
            registration_text(reply.registration_id)
        );
    }
    Ok(exit_for(&reply))
}

/// `dynreg arm [--registration ID]`.
pub fn arm(instance: &Instance, registration: Option<u64>) -> anyhow::Result<ExitCode> {
    let Some(wanted) = registration else {
        // Nothing is armed without a name: say which one is in use and how to arm it.
        let in_use = request(
            instance,
            ControlService::Registration,
            ControlOp::Query,
            0,
            0,
            Duration::from_secs(1),
        );
        let hint = match in_use {
            Ok(r) if r.registration_id != 0 => format!(
                "in use: {}; to arm it: dynreg arm --registration {}",
                r.message,
                registration_text(r.registration_id)
            ),
            Ok(_) => "nothing is registered yet: dynreg register first".to_owned(),
            Err(e) => format!("registration does not answer ({e}); see dynreg status"),
        };
        eprintln!("dynreg: arm: name the registration to arm (--registration ID): {hint}");
        return Ok(ExitCode::from(EXIT_USAGE));
    };
    let reply = request(
        instance,
        ControlService::Gate,
        ControlOp::Arm,
        0,
        wanted,
        REQUEST_TIMEOUT,
    )?;
    println!(
        "{}",
        describe_reply(ControlOp::Arm, &reply, ControlService::Gate)
    );
    if accepted(&reply) && reply.registration_id != wanted {
        // The gate armed another registration than the one named: take it back at once.
        let hold = request(
            instance,
            ControlService::Gate,
            ControlOp::Hold,
            0,
            0,
            REQUEST_TIMEOUT,
        );
        bail!(
            "the gate armed registration {} although {} was named; {}",
            registration_text(reply.registration_id),
            registration_text(wanted),
            match hold {
                Ok(h) if accepted(&h) => "it was told to hold".to_owned(),
                Ok(h) => format!("hold refused: {}", h.message),
                Err(e) => format!("hold failed: {e}"),
            }
        );
    }
    Ok(exit_for(&reply))
}

fn exit_for(reply: &ControlReply) -> ExitCode {
    if accepted(reply) {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// `<op>: ok (<code>)` or `<op>: refused (<code>)`, the gate's state, the registration and
/// the stage's message.
pub fn describe_reply(op: ControlOp, reply: &ControlReply, service: ControlService) -> String {
    let verdict = if accepted(reply) { "ok" } else { "refused" };
    let mut line = format!("{op}: {verdict}");
    match ReplyCode::from_code(reply.code) {
        Some(code) => line.push_str(&format!(" ({code})")),
        None if reply.code != 0 => line.push_str(&format!(" (code {})", reply.code)),
        None => {}
    }
    if service == ControlService::Gate {
        let state = GateState::from_code(reply.state).map_or("unknown", |s| s.name());
        let mode = GateMode::from_code(reply.mode).map_or("unknown", |m| m.name());
        line.push_str(&format!(
            "; state {state}, mode {mode}, reasons {}",
            Reasons(reply.reasons)
        ));
    }
    if reply.registration_id != 0 {
        line.push_str(&format!(
            "; registration {}",
            registration_text(reply.registration_id)
        ));
    }
    if !reply.message.as_str().is_empty() {
        line.push_str(&format!(": {}", reply.message));
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_messages::Text;

    #[test]
    fn registration_ids_read_back_as_printed() {
        let id = 0x00ab_cdef_0123_4567;
        assert_eq!(registration_text(id), "00abcdef01234567");
        assert_eq!(parse_registration_id(&registration_text(id)), Ok(id));
        assert_eq!(parse_registration_id("0xabcdef01234567"), Ok(id));
        assert_eq!(parse_registration_id("ABCDEF01234567"), Ok(id));
        for bad in ["", "0x", "xyz", "-1", "+1", "00abcdef012345678", "12 34"] {
            assert!(parse_registration_id(bad).is_err(), "{bad:?}");
        }
        assert!(parse_registration_id("0000000000000000").is_err());
    }

    #[test]
    fn a_reply_is_accepted_only_when_its_code_agrees() {
        let mut reply = ControlReply {
            accepted: 1,
            code: ReplyCode::Armed.code(),
            ..ControlReply::default()
        };
        assert!(accepted(&reply));
        reply.code = ReplyCode::RegistrationMismatch.code();
        assert!(!accepted(&reply), "a refusal code with accepted set");
        reply.code = 0;
        assert!(accepted(&reply), "a server that sets no code");
        reply.accepted = 0;
        reply.code = ReplyCode::Armed.code();
        assert!(!accepted(&reply));
    }

    #[test]
    fn a_refusal_prints_its_code_and_message() {
        let reply = ControlReply {
            accepted: 0,
            code: ReplyCode::Tracking.code(),
            registration_id: 0x1234,
            message: Text::new("the gate is tracking"),
            ..ControlReply::default()
        };
        assert_eq!(
            describe_reply(ControlOp::Register, &reply, ControlService::Registration),
            "register: refused (tracking); registration 0000000000001234: the gate is tracking"
        );
    }
}
