//! TensorBoard event files: `DIR/tb/events.out.tfevents.<seconds>.<host>.<pid>`, one scalar per tag and
//! generation (step = generation), so that `tensorboard --logdir runs/` shows every run of `runs/` side by side.
//!
//! The format is TensorBoard's: a file of TFRecords, each
//!
//! ```text
//! u64 length (little endian) | u32 masked CRC32C of those 8 bytes | data | u32 masked CRC32C of data
//! masked(crc) = ((crc >> 15) | (crc << 17)) + 0xa282ead8   (wrapping, on u32)
//! ```
//!
//! around a `tensorflow.Event` protocol buffer (`tensorboard/compat/proto/event.proto`): `wall_time` (double,
//! 1), `step` (int64, 2) and one of `file_version` (string, 3; the first record says `brain.Event:2`), `summary`
//! (5: repeated `Value { tag = 1, simple_value (float) = 2 }`) or `session_log` (7: `{ status = 1 }`). The
//! messages are written with prost from the structs below, declared by hand because these few fields are all
//! gprl writes (the Rust crates that write the format are unmaintained or pull in a whole protobuf runtime).
//!
//! Every session (a run, or a resumed one) writes a new file: its name sorts after the earlier files of the
//! directory, as TensorBoard reads them in name order, and it opens with a `SessionLog { status: START }` at the
//! session's first generation, TensorBoard's own restart marker, which makes its reader drop what an earlier
//! session logged for that generation and later ones (a session killed after logging a generation whose
//! checkpoint did not reach the disk runs that generation again).
//!
//! The log never changes a run and never stops one: [`TensorBoardLog`] is a [`Progress`] that encodes each
//! generation's scalars (a few hundred bytes) and hands them to a thread of its own, which appends and flushes
//! them, so a slow disk never holds up the engine. The first I/O error is a warning on stderr and ends the log;
//! the run goes on. The scalars are `float32` (TensorBoard's `simple_value`); `history.csv` keeps the exact
//! numbers.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message;

use crate::console::errln;
use gprl_engine::progress::{GenerationDetail, GenerationReport, Progress, RunStart, Written};

/// The run directory's subdirectory that holds the event files (`tensorboard --logdir runs/` finds it).
pub(crate) const TB_DIR: &str = "tb";

/// The start of every event file's name, as TensorBoard's reader looks for it.
pub(crate) const FILE_PREFIX: &str = "events.out.tfevents.";

/// The `file_version` of the first record: events with a step, whose restarts a `SessionLog` marks.
pub(crate) const FILE_VERSION: &str = "brain.Event:2";

/// `tensorflow.Event`, the fields gprl writes.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    /// Seconds since the Unix epoch when the event was written.
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    /// The generation.
    #[prost(int64, tag = "2")]
    pub step: i64,
    /// What the event holds.
    #[prost(oneof = "What", tags = "3, 5, 7")]
    pub what: Option<What>,
}

/// `tensorflow.Event.what`, the variants gprl writes.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum What {
    /// The format version, in the file's first record.
    #[prost(string, tag = "3")]
    FileVersion(String),
    /// Scalars.
    #[prost(message, tag = "5")]
    Summary(Summary),
    /// A session's start (field 6 is the deprecated `log_message`).
    #[prost(message, tag = "7")]
    SessionLog(SessionLog),
}

/// `tensorflow.Summary`: a list of values.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    /// The values.
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value` with a scalar (`simple_value`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    /// The curve's name, e.g. `score/best_mean`.
    #[prost(string, tag = "1")]
    pub tag: String,
    /// Its value at this step. `simple_value` is a member of the `value` oneof in TensorFlow's
    /// `summary.proto`, not a plain proto3 float: a plain one is left out of the encoding when it is 0.0, and
    /// TensorBoard's reader then finds a value without a kind and drops the point.
    #[prost(oneof = "Value", tags = "2")]
    pub value: Option<Value>,
}

/// `tensorflow.Summary.Value.value`, the one kind gprl writes.
#[derive(Clone, Copy, PartialEq, prost::Oneof)]
pub enum Value {
    /// A scalar.
    #[prost(float, tag = "2")]
    SimpleValue(f32),
}

/// `tensorflow.SessionLog`: gprl writes `START` only.
#[derive(Clone, PartialEq, prost::Message)]
pub struct SessionLog {
    /// [`SESSION_START`].
    #[prost(int32, tag = "1")]
    pub status: i32,
}

/// `SessionLog.SessionStatus.START`.
pub(crate) const SESSION_START: i32 = 1;

/// The CRC32C (Castagnoli) of `data`, masked as TFRecords store it (the module doc's formula): a CRC over data
/// that holds CRCs itself is weak, so the stored value is rotated and offset.
pub(crate) fn masked_crc32c(data: &[u8]) -> u32 {
    mask(crc32c::crc32c(data))
}

/// The TFRecord mask of a CRC.
fn mask(crc: u32) -> u32 {
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Appends `data` to `out` as one TFRecord.
pub(crate) fn frame(data: &[u8], out: &mut Vec<u8>) {
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
}

/// Appends `event` to `out` as one TFRecord.
pub fn frame_event(event: &Event, out: &mut Vec<u8>) {
    frame(&event.encode_to_vec(), out);
}

/// Seconds since the Unix epoch now (0 before 1970: a clock that wrong only mislabels the log).
fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The scalars of one generation: `(tag, value)`, in the order they are written. Which tags there are, and
/// what each means, is documented in `docs/runs.md`.
pub(crate) fn scalars(r: &GenerationReport) -> Vec<(&'static str, f64)> {
    let mut out = vec![
        ("score/best_mean", r.best_mean),
        ("score/population_mean", r.population_mean),
        ("front/size", r.front_size as f64),
        ("complexity/pick", f64::from(r.pick_complexity)),
        ("complexity/best", f64::from(r.best_complexity)),
        ("speed/episodes_per_second", r.generation_episodes_per_second),
        ("speed/session_steps_per_second", r.steps_per_second),
        ("episodes/total", r.episodes as f64),
        (
            "episodes/fraction_of_plan",
            if r.planned_episodes > 0 {
                r.episodes as f64 / r.planned_episodes as f64
            } else {
                0.0
            },
        ),
    ];
    if let Some(u) = r.utilisation {
        out.push(("workers/utilisation", u));
    }
    out
}

/// The event of one generation's scalars.
pub fn generation_event(r: &GenerationReport, wall_time: f64) -> Event {
    Event {
        wall_time,
        step: i64::from(r.generation),
        what: Some(What::Summary(Summary {
            value: scalars(r)
                .into_iter()
                .map(|(tag, v)| SummaryValue {
                    tag: tag.to_string(),
                    value: Some(Value::SimpleValue(v as f32)),
                })
                .collect(),
        })),
    }
}

/// The two records a session's file opens with: the format version, and the session's start at
/// `first_generation`.
pub(crate) fn session_header(first_generation: u32, wall_time: f64) -> Vec<u8> {
    let mut out = Vec::new();
    frame_event(
        &Event {
            wall_time,
            step: 0,
            what: Some(What::FileVersion(FILE_VERSION.to_string())),
        },
        &mut out,
    );
    frame_event(
        &Event {
            wall_time,
            step: i64::from(first_generation),
            what: Some(What::SessionLog(SessionLog { status: SESSION_START })),
        },
        &mut out,
    );
    out
}

/// The seconds field of an event file's name (`events.out.tfevents.<seconds>.…`), if it is one.
fn file_seconds(name: &str) -> Option<u64> {
    name.strip_prefix(FILE_PREFIX)?.split('.').next()?.parse().ok()
}

/// This machine's name as it may stand in a file name: characters other than ASCII letters, digits, `-` and
/// `_` become `_`.
fn host_for_file_name() -> String {
    super::lock::hostname()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The path of a new event file in `tb`: `events.out.tfevents.<seconds>.<host>.<pid>`, its seconds the
/// clock's but later than every event file already there, so that it sorts after them (TensorBoard reads a
/// directory's files in name order, and the restart marker must come after what it replaces).
pub(crate) fn new_file_path(tb: &Path, now_seconds: u64) -> PathBuf {
    let latest = std::fs::read_dir(tb)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| file_seconds(&e.file_name().to_string_lossy()))
        .max();
    let seconds = latest.map_or(now_seconds, |l| now_seconds.max(l.saturating_add(1)));
    tb.join(format!(
        "{FILE_PREFIX}{seconds:010}.{}.{}",
        host_for_file_name(),
        std::process::id()
    ))
}

/// What the writer thread is sent: records to append, or the end.
type Chunk = Vec<u8>;

/// Appends chunks of records to one event file on a thread of its own.
struct EventWriter {
    /// Where the chunks go (dropped to end the thread).
    tx: Option<Sender<Chunk>>,
    /// The thread, joined by [`EventWriter::close`].
    handle: Option<JoinHandle<()>>,
}

impl EventWriter {
    /// Creates `path` (and its directory) and starts the thread; the error names the path.
    fn create(path: PathBuf) -> Result<EventWriter, String> {
        let fail = |e: std::io::Error| format!("{}: {e}", path.display());
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(fail)?;
        }
        let file = File::options().write(true).create_new(true).open(&path).map_err(fail)?;
        let (tx, rx) = channel::<Chunk>();
        let handle = std::thread::Builder::new()
            .name("gprl-tensorboard".into())
            .spawn(move || write_chunks(&path, BufWriter::new(file), rx))
            .map_err(|e| format!("cannot start the TensorBoard writer thread: {e}"))?;
        Ok(EventWriter {
            tx: Some(tx),
            handle: Some(handle),
        })
    }

    /// Queues `chunk` (never blocks; a writer that stopped on an error drops it).
    fn send(&self, chunk: Chunk) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(chunk);
        }
    }

    /// Writes what was queued and ends the thread.
    fn close(&mut self) {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Drop for EventWriter {
    fn drop(&mut self) {
        self.close();
    }
}

/// The writer thread: appends and flushes each chunk; on the first error, warns and ends (later chunks are
/// dropped with the channel).
fn write_chunks(path: &Path, mut out: BufWriter<File>, rx: Receiver<Chunk>) {
    while let Ok(chunk) = rx.recv() {
        if let Err(e) = out.write_all(&chunk).and_then(|()| out.flush()) {
            warn(&format!("{}: {e}", path.display()));
            return;
        }
    }
}

/// The one warning of a log that cannot be written.
fn warn(problem: &str) {
    tracing::warn!("TensorBoard log: {problem}");
    errln!("gprl: cannot write the TensorBoard log ({problem}); the run goes on without it");
}

/// A [`Progress`] that logs every generation to a new event file in `DIR/tb/` and passes every event on to
/// `inner`.
pub(crate) struct TensorBoardLog {
    /// Where the events go too (the progress bar or lines).
    inner: Box<dyn Progress>,
    /// The `tb` directory.
    dir: PathBuf,
    /// The file's writer, from the session's start until its end or the first error opening it.
    writer: Option<EventWriter>,
}

impl TensorBoardLog {
    /// Logs to `run_dir/tb/` and passes events on to `inner`. Nothing is created before the session starts.
    pub(crate) fn new(run_dir: &Path, inner: Box<dyn Progress>) -> TensorBoardLog {
        TensorBoardLog {
            inner,
            dir: run_dir.join(TB_DIR),
            writer: None,
        }
    }
}

impl Progress for TensorBoardLog {
    fn start(&mut self, s: &RunStart) {
        self.inner.start(s);
        let now = now();
        match EventWriter::create(new_file_path(&self.dir, now as u64)) {
            Ok(writer) => {
                writer.send(session_header(s.first_generation, now));
                self.writer = Some(writer);
            }
            Err(problem) => warn(&problem),
        }
    }

    fn generation(&mut self, r: &GenerationReport) {
        self.inner.generation(r);
        if let Some(writer) = &self.writer {
            let mut chunk = Vec::with_capacity(512);
            frame_event(&generation_event(r, now()), &mut chunk);
            writer.send(chunk);
        }
    }

    fn message(&mut self, text: &str) {
        self.inner.message(text);
    }

    fn warning(&mut self, text: &str) {
        self.inner.warning(text);
    }

    fn finish(&mut self) {
        if let Some(mut writer) = self.writer.take() {
            writer.close();
        }
        self.inner.finish();
    }

    // A wrapper forwards what its inner progress asks for too (the live page's detail and checkpoint events).
    fn wants_detail(&self) -> bool {
        self.inner.wants_detail()
    }

    fn detail(&mut self, detail: &GenerationDetail) {
        self.inner.detail(detail);
    }

    fn checkpoint_written(&mut self, generation: u32) -> Option<Written> {
        self.inner.checkpoint_written(generation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads the TFRecords of `bytes`, checking both CRCs of each.
    fn records(mut bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        while !bytes.is_empty() {
            let len_bytes: [u8; 8] = bytes[..8].try_into().unwrap();
            let len = u64::from_le_bytes(len_bytes) as usize;
            assert_eq!(
                u32::from_le_bytes(bytes[8..12].try_into().unwrap()),
                masked_crc32c(&len_bytes)
            );
            let data = &bytes[12..12 + len];
            let crc = u32::from_le_bytes(bytes[12 + len..16 + len].try_into().unwrap());
            assert_eq!(crc, masked_crc32c(data));
            out.push(data.to_vec());
            bytes = &bytes[16 + len..];
        }
        out
    }

    fn report() -> GenerationReport {
        GenerationReport {
            generation: 3,
            generations: 6,
            episodes: 1200,
            planned_episodes: 4800,
            episodes_per_second: 900.0,
            steps_per_second: 1.5e5,
            best_mean: 500.0,
            best_complexity: 4,
            front_size: 2,
            generation_episodes_per_second: 1234.5,
            evaluator_status: None,
            population_mean: 250.25,
            pick_complexity: 3,
            utilisation: Some(0.75),
        }
    }

    #[test]
    fn crc32c_matches_the_published_check_values() {
        // The CRC-32C check value ("123456789") and RFC 3720's B.4 vectors (32 bytes of 0x00, of 0xff, 0..=31).
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(crc32c::crc32c(&[0u8; 32]), 0x8a91_36aa);
        assert_eq!(crc32c::crc32c(&[0xffu8; 32]), 0x62a8_ab43);
        let ascending: Vec<u8> = (0..32).collect();
        assert_eq!(crc32c::crc32c(&ascending), 0x46dd_794e);
    }

    #[test]
    fn the_mask_rotates_right_by_15_and_adds_the_constant() {
        // 0xe3069283 rotated right by 15 is 0x2507c60d (low 15 bits 0x1283 move to the top); + 0xa282ead8.
        assert_eq!(mask(0xe306_9283), 0xc78a_b0e5);
        assert_eq!(masked_crc32c(b"123456789"), 0xc78a_b0e5);
        // Wrapping: 0 rotates to 0; u32::MAX rotates to itself and the sum wraps.
        assert_eq!(mask(0), 0xa282_ead8);
        assert_eq!(mask(u32::MAX), 0xa282_ead7);
    }

    #[test]
    fn a_scalar_event_is_framed_byte_for_byte_as_decoded_by_hand() {
        let event = Event {
            wall_time: 1.5,
            step: 3,
            what: Some(What::Summary(Summary {
                value: vec![SummaryValue {
                    tag: "a".into(),
                    value: Some(Value::SimpleValue(2.0)),
                }],
            })),
        };
        let data: Vec<u8> = [
            &[0x09][..],                     // field 1, 64-bit: wall_time
            &[0, 0, 0, 0, 0, 0, 0xf8, 0x3f], // 1.5 as a little-endian double
            &[0x10, 0x03],                   // field 2, varint: step 3
            &[0x2a, 0x0a],                   // field 5, 10 bytes: summary
            &[0x0a, 0x08],                   //   field 1, 8 bytes: one value
            &[0x0a, 0x01, b'a'],             //     field 1, 1 byte: tag "a"
            &[0x15, 0x00, 0x00, 0x00, 0x40], //     field 2, 32-bit: 2.0f
        ]
        .concat();
        assert_eq!(event.encode_to_vec(), data);
        let mut framed = Vec::new();
        frame_event(&event, &mut framed);
        assert_eq!(framed.len(), 8 + 4 + 23 + 4);
        assert_eq!(framed[..8], [23, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(framed[8..12], mask(crc32c::crc32c(&framed[..8])).to_le_bytes());
        assert_eq!(framed[12..35], data[..]);
        assert_eq!(framed[35..], mask(crc32c::crc32c(&data)).to_le_bytes());
        assert_eq!(records(&framed), vec![data]);
    }

    #[test]
    fn a_session_opens_with_the_file_version_and_its_start() {
        let recs = records(&session_header(7, 10.0));
        assert_eq!(recs.len(), 2);
        // By hand: wall_time 10.0 (0x4024000000000000), then file_version (field 3, 13 bytes); step 0 is left out.
        let wall = [0x09, 0, 0, 0, 0, 0, 0, 0x24, 0x40];
        assert_eq!(recs[0], [&wall[..], &[0x1a, 13], b"brain.Event:2"].concat());
        // step 7 (field 2), session_log (field 7, 2 bytes) with status START (field 1 = 1).
        assert_eq!(recs[1], [&wall[..], &[0x10, 0x07, 0x3a, 0x02, 0x08, 0x01]].concat());
        let version = Event::decode(&recs[0][..]).unwrap();
        assert_eq!(version.step, 0);
        assert_eq!(version.what, Some(What::FileVersion(FILE_VERSION.into())));
        let start = Event::decode(&recs[1][..]).unwrap();
        assert_eq!(start.step, 7);
        assert_eq!(start.wall_time, 10.0);
        assert_eq!(start.what, Some(What::SessionLog(SessionLog { status: SESSION_START })));
    }

    #[test]
    fn a_generation_is_one_event_at_its_step_with_every_scalar() {
        let e = generation_event(&report(), 2.0);
        assert_eq!(e.step, 3);
        let Some(What::Summary(s)) = e.what else {
            panic!("not a summary: {e:?}")
        };
        let got: Vec<(&str, f32)> = s
            .value
            .iter()
            .map(|v| match v.value {
                Some(Value::SimpleValue(x)) => (v.tag.as_str(), x),
                None => panic!("{} has no value", v.tag),
            })
            .collect();
        assert_eq!(
            got,
            [
                ("score/best_mean", 500.0),
                ("score/population_mean", 250.25),
                ("front/size", 2.0),
                ("complexity/pick", 3.0),
                ("complexity/best", 4.0),
                ("speed/episodes_per_second", 1234.5),
                ("speed/session_steps_per_second", 1.5e5),
                ("episodes/total", 1200.0),
                ("episodes/fraction_of_plan", 0.25),
                ("workers/utilisation", 0.75),
            ]
        );
        // Without a known utilisation there is no such curve (not a made-up 0).
        let mut r = report();
        r.utilisation = None;
        assert!(scalars(&r).iter().all(|(tag, _)| !tag.starts_with("workers/")));
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("gprl-tb-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_new_file_sorts_after_the_files_already_there() {
        let tb = scratch("names");
        let first = new_file_path(&tb, 1_700_000_000);
        let name = first.file_name().unwrap().to_string_lossy().into_owned();
        assert!(name.starts_with("events.out.tfevents.1700000000."), "{name}");
        assert!(name.ends_with(&format!(".{}", std::process::id())), "{name}");
        std::fs::create_dir_all(&tb).unwrap();
        std::fs::write(&first, b"").unwrap();
        // A clock that went back, or a second session within the same second, still sorts later.
        let second = new_file_path(&tb, 1_600_000_000);
        assert!(
            second
                .file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("events.out.tfevents.1700000001.")
        );
        assert!(second > first);
        std::fs::remove_dir_all(&tb).unwrap();
    }

    #[test]
    fn the_log_holds_the_header_and_one_event_per_generation() {
        let run = scratch("log");
        let start = RunStart {
            env: "CartPole-v1".into(),
            generations: 6,
            first_generation: 3,
            planned_episodes: 4800,
            done_episodes: 0,
            evaluator: "1 thread".into(),
        };
        let mut log = TensorBoardLog::new(&run, Box::new(gprl_engine::progress::Silent));
        log.start(&start);
        log.generation(&report());
        log.finish();
        let files: Vec<PathBuf> = std::fs::read_dir(run.join(TB_DIR))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(files.len(), 1, "{files:?}");
        let recs = records(&std::fs::read(&files[0]).unwrap());
        assert_eq!(recs.len(), 3);
        let steps: Vec<i64> = recs.iter().map(|r| Event::decode(&r[..]).unwrap().step).collect();
        assert_eq!(steps, [0, 3, 3]);
        std::fs::remove_dir_all(&run).unwrap();
    }

    #[test]
    fn a_log_that_cannot_be_created_is_a_warning_and_the_events_still_pass_on() {
        /// Counts the generations it is told of.
        struct Count(std::rc::Rc<std::cell::Cell<u32>>);
        impl Progress for Count {
            fn start(&mut self, _: &RunStart) {}
            fn generation(&mut self, _: &GenerationReport) {
                self.0.set(self.0.get() + 1);
            }
            fn message(&mut self, _: &str) {}
            fn finish(&mut self) {}
        }
        let run = scratch("blocked");
        std::fs::create_dir_all(&run).unwrap();
        // `tb` is a file: the directory cannot be made.
        std::fs::write(run.join(TB_DIR), b"").unwrap();
        let seen = std::rc::Rc::new(std::cell::Cell::new(0));
        let mut log = TensorBoardLog::new(&run, Box::new(Count(seen.clone())));
        log.start(&RunStart {
            env: "CartPole-v1".into(),
            generations: 1,
            first_generation: 0,
            planned_episodes: 1,
            done_episodes: 0,
            evaluator: "1 thread".into(),
        });
        log.generation(&report());
        log.finish();
        assert_eq!(seen.get(), 1);
        assert!(log.writer.is_none());
        std::fs::remove_dir_all(&run).unwrap();
    }

    /// `tensorflow.Summary.Value` as TensorBoard's reader sees it: the kind of value is whichever field of the
    /// oneof is present, and a value with none is dropped. Declared here, apart from the writer's structs, so
    /// that it reads what the bytes hold.
    #[derive(Clone, PartialEq, prost::Message)]
    struct ReadValue {
        #[prost(string, tag = "1")]
        tag: String,
        #[prost(float, optional, tag = "2")]
        simple_value: Option<f32>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    struct ReadSummary {
        #[prost(message, repeated, tag = "1")]
        value: Vec<ReadValue>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    struct ReadEvent {
        #[prost(int64, tag = "2")]
        step: i64,
        #[prost(message, optional, tag = "5")]
        summary: Option<ReadSummary>,
    }

    #[test]
    fn zero_values_are_written_and_read_back_from_the_event_file() {
        let run = scratch("zeros");
        let mut r = report();
        // Generation 0 of a run whose best policy is the empty one, on an idle evaluator.
        r.generation = 0;
        r.best_mean = 0.0;
        r.population_mean = -0.0;
        r.best_complexity = 0;
        r.pick_complexity = 0;
        r.utilisation = Some(0.0);
        let mut log = TensorBoardLog::new(&run, Box::new(gprl_engine::progress::Silent));
        log.start(&RunStart {
            env: "CartPole-v1".into(),
            generations: 6,
            first_generation: 0,
            planned_episodes: 4800,
            done_episodes: 0,
            evaluator: "1 thread".into(),
        });
        log.generation(&r);
        log.finish();
        let file = std::fs::read_dir(run.join(TB_DIR))
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path();
        let recs = records(&std::fs::read(file).unwrap());
        let event = ReadEvent::decode(&recs[2][..]).unwrap();
        let values: Vec<(String, Option<f32>)> = event
            .summary
            .unwrap()
            .value
            .into_iter()
            .map(|v| (v.tag, v.simple_value))
            .collect();
        let expected: Vec<(String, Option<f32>)> = scalars(&r)
            .into_iter()
            .map(|(tag, v)| (tag.to_string(), Some(v as f32)))
            .collect();
        assert_eq!(values, expected);
        for tag in [
            "score/best_mean",
            "complexity/best",
            "complexity/pick",
            "workers/utilisation",
        ] {
            assert!(values.contains(&(tag.to_string(), Some(0.0))), "{tag}: {values:?}");
        }
        // -0.0 keeps its sign bit.
        let pop = values.iter().find(|v| v.0 == "score/population_mean").unwrap();
        assert!(pop.1.unwrap().is_sign_negative());
        std::fs::remove_dir_all(&run).unwrap();
    }
}
