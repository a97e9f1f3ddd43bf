//! `events.jsonl`: the run's event log, one JSON object per line, appended as things happen, for scripts and for
//! the page of a finished run (`gprl show DIR --http`).
//!
//! Every line has `time` (RFC 3339, UTC, milliseconds), `event` and `generation` (the generation the event
//! belongs to: the one just done, or the one being evaluated when a worker joins or leaves), then the event's
//! own fields:
//!
//! | `event` | fields |
//! |---|---|
//! | `run_started` | `env`, `generations`, `planned_episodes`, `done_episodes`, `evaluator` |
//! | `generation_done` | `episodes`, `planned_episodes`, `best_mean`, `best_complexity`, `front_size`, `episodes_per_second`, `generation_episodes_per_second` (+ `budget`, `population_mean`, `pick` with the live page) |
//! | `checkpoint_written` | (the generation it holds) |
//! | `worker_joined` | `worker`, `id`, `kind`, `slots` |
//! | `worker_left` | `worker`, `id`, `why`, `requeued` |
//! | `worker_quarantined` | `worker`, `id`, `why` |
//! | `run_finished` | `policy` (the chosen id), `test_mean` |
//! | `run_stopped` | (the last completed generation, or `null`) |
//! | `run_failed` | `error` |
//!
//! The log is written by the web thread ([`super::Live`]), never by the engine, and nothing reads it back
//! during a run: a run's result cannot depend on it. A failed write is reported once and ends the log, not the
//! run.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::console::errln;
use serde_json::{Map, Value};

/// The log's file name in the run directory.
pub(crate) const EVENTS_FILE: &str = "events.jsonl";

/// `events.jsonl`, appended to line by line. The file is opened (created, or appended to: a resumed run goes on
/// in the same log) at the first event, so a run that stops before any leaves its directory as it was.
pub(crate) struct EventLog {
    /// The file's path.
    path: PathBuf,
    /// The open file, once the first event came.
    file: Option<std::fs::File>,
    /// A write failed (said once): the log has ended.
    failed: bool,
}

impl EventLog {
    /// The log `dir/events.jsonl`.
    pub(crate) fn new(dir: &Path) -> EventLog {
        EventLog {
            path: dir.join(EVENTS_FILE),
            file: None,
            failed: false,
        }
    }

    /// Whether an event was written.
    pub(crate) fn is_open(&self) -> bool {
        self.file.is_some()
    }

    /// Appends one event line: `time`, `event`, `generation`, then `fields` (an object; other values are
    /// ignored). Returns the line's object.
    pub(crate) fn append(&mut self, event: &str, generation: Option<u32>, fields: Value) -> Value {
        let line = event_line(SystemTime::now(), event, generation, fields);
        if self.failed {
            return line;
        }
        let mut text = line.to_string();
        text.push('\n');
        let written = match &mut self.file {
            Some(file) => file.write_all(text.as_bytes()),
            None => drop_cut_line(&self.path)
                .and_then(|()| std::fs::OpenOptions::new().create(true).append(true).open(&self.path))
                .and_then(|mut file| {
                    // One write per line, so a reader never sees half an event (appends of one buffer are atomic).
                    file.write_all(text.as_bytes())?;
                    self.file = Some(file);
                    Ok(())
                }),
        };
        if let Err(e) = written {
            errln!(
                "gprl: cannot write {}: {e}; the run goes on without its event log",
                self.path.display()
            );
            self.failed = true;
            self.file = None;
        }
        line
    }
}

/// Cuts a last line without its newline off the log at `path` (a write the disk could not finish, e.g. when it
/// was full): the log then holds whole events only, and the resumed run's first event starts a line of its own.
fn drop_cut_line(path: &Path) -> std::io::Result<()> {
    let bytes = match std::fs::read(path) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    };
    if bytes.last().is_none_or(|&b| b == b'\n') {
        return Ok(());
    }
    let whole = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    std::fs::OpenOptions::new()
        .write(true)
        .open(path)?
        .set_len(whole as u64)
}

/// The object of one event at `time` (`fields` override nothing: the three common keys are set last).
pub(crate) fn event_line(time: SystemTime, event: &str, generation: Option<u32>, fields: Value) -> Value {
    let mut m = match fields {
        Value::Object(fields) => fields,
        _ => Map::new(),
    };
    m.insert("time".into(), Value::String(rfc3339(time)));
    m.insert("event".into(), Value::String(event.into()));
    m.insert("generation".into(), generation.map_or(Value::Null, Value::from));
    Value::Object(m)
}

/// Reads the events of `dir/events.jsonl` (none if it does not exist); a line that is not a JSON object (e.g.
/// the last one of a killed run, cut short) is skipped.
pub(crate) fn read(dir: &Path) -> Vec<Value> {
    let Ok(text) = std::fs::read_to_string(dir.join(EVENTS_FILE)) else {
        return Vec::new();
    };
    text.lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(Value::is_object)
        .collect()
}

/// `time` as RFC 3339 in UTC with milliseconds, e.g. `2026-12-15T10:31:02.123Z` (a time before 1970 is
/// written as the epoch).
pub(crate) fn rfc3339(time: SystemTime) -> String {
    let d = time.duration_since(UNIX_EPOCH).unwrap_or_default();
    let secs = d.as_secs();
    let (days, rest) = (secs / 86_400, secs % 86_400);
    let (y, m, day) = civil_from_days(days as i64);
    format!(
        "{y:04}-{m:02}-{day:02}T{:02}:{:02}:{:02}.{:03}Z",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60,
        d.subsec_millis()
    )
}

/// The proleptic Gregorian (year, month, day) of `z` days after 1970-01-01 (Howard Hinnant's `civil_from_days`,
/// <https://howardhinnant.github.io/date_algorithms.html>): eras of 400 years, years starting in March so the
/// leap day comes last.
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn check(secs: u64, millis: u64, expected: &str) {
        let t = UNIX_EPOCH + Duration::from_secs(secs) + Duration::from_millis(millis);
        assert_eq!(rfc3339(t), expected, "{secs} s");
    }

    #[test]
    fn a_cut_off_last_line_is_dropped_before_the_next_event() {
        let dir = std::env::temp_dir().join(format!("gprl-events-cut-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(EVENTS_FILE);
        // What a full disk left: one whole event, then half of the next.
        std::fs::write(&path, "{\"event\":\"run_started\"}\n{\"event\":\"gener").unwrap();
        let mut log = EventLog::new(&dir);
        log.append("resumed", Some(3), Value::Null);
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert_eq!(lines[0], "{\"event\":\"run_started\"}");
        let last: Value = serde_json::from_str(lines[1]).unwrap();
        assert_eq!(last["event"], "resumed");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn times_are_rfc3339_utc() {
        check(0, 0, "1970-01-01T00:00:00.000Z");
        // 2000-02-29 (a leap day of a century leap year): 10957 days after the epoch, then 59 more.
        check((10_957 + 59) * 86_400 + 3_723, 45, "2000-02-29T01:02:03.045Z");
        // 2026-12-15: 2027-01-01 is 57 × 365 + 14 leap days = 20819 days after the epoch; 17 days before it.
        check(20_802 * 86_400 + 86_399, 999, "2026-12-15T23:59:59.999Z");
        // 2100 is not a leap year: 59 days after 2100-01-01 (130 × 365 + 32 leap days = 47482) is March 1st.
        check((47_482 + 59) * 86_400, 0, "2100-03-01T00:00:00.000Z");
    }

    #[test]
    fn lines_carry_time_event_generation_then_fields() {
        let line = event_line(
            UNIX_EPOCH,
            "worker_left",
            Some(3),
            serde_json::json!({"worker": "w", "requeued": 2}),
        );
        // serde_json's maps sort their keys.
        assert_eq!(
            line.to_string(),
            r#"{"event":"worker_left","generation":3,"requeued":2,"time":"1970-01-01T00:00:00.000Z","worker":"w"}"#
        );
        let none = event_line(UNIX_EPOCH, "run_stopped", None, Value::Null);
        assert_eq!(none["generation"], Value::Null);
    }
}
