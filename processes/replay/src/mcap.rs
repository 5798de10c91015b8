//! `tilt3d-replay FILE.mcap`: a recording of the live group (the raw
//! channels of [`tilt3d_shared_types::recording`]) re-run through the mapping
//! core, deterministically and as fast as the CPU allows, and compared with
//! the map tiles the live mapper published.
//!
//! # Why the replay reproduces the live map exactly
//!
//! The live mapper's map is a function of the recorded data only, by three
//! rules that the mapper process and this replay share:
//! 1. **Samples**: before scan s is fed (mapping the held scan s − 1, Eq. 10),
//!    the histories hold exactly the turntable and pose samples stamped at
//!    or before `s.last_beam_stamp_ns`, in stream order
//!    ([`tilt3d_mapper::state_gate`]; the live mapper queues what it
//!    receives in the same gate, and counts the rare sample that arrives too
//!    late for it in mapper_stats.json).
//! 2. **Clock**: obstacle forgetting (docs/system.md §9) runs on the scans'
//!    stamps inside the mapping core, never on the wall clock.
//! 3. **Load**: what overload changed is recorded and re-applied: a scan the
//!    live mapper shed (or skipped after a restart) has no tile, so a
//!    recorded scan whose neighbours' tiles are consecutive but which has no
//!    tile itself is not fed, nor is one after the last tile (the recorder
//!    stops after the mapper) or, when the recording holds the mapper's
//!    first tile, before it; and each scan is mapped degraded exactly when
//!    its recorded verdict says it was.
//!
//! After each fed scan, the replay cuts its grid at the recorded tile's
//! origin and compares every cell (elevation steps, obstacle memory), and
//! compares the front-strip verdict, the tile's cut position included
//! (both are cut at [`cut_pose`]: the robot at the mapped scan's last beam). `matches_recording` in replay.json is true when every
//! recorded tile and verdict was reproduced; `exact_expected` lists what in
//! the recording makes exact reproduction impossible (recorder gaps, a
//! mapper restart from a checkpoint, other parameters from `--config`).
//!
//! Outputs (besides the files every replay writes, see the crate documentation): `replay.mcap`,
//! written with the recorder's library (`tilt3d_viz`): the scans fed, every
//! state, the replay's own tiles, verdicts and DAF point clouds, on the same
//! Foxglove and raw channels as a live recording, with the configuration
//! used; it opens in Foxglove and replays to itself.
//!
//! Reading: a channel on a raw topic with another schema name (another wire
//! version) or encoding is refused with an error naming topic and schema; a
//! raw message of the wrong size is counted and dropped; a truncated or
//! corrupt file is an error naming the file. The recording is read into
//! memory whole (tiles: 30 kB each).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use ::mcap::records::Record;
use tilt3d_config::RobotConfig;
use tilt3d_mapper::Mapper;
use tilt3d_mapper::state_gate::{GateCounters, StateGate, cut_pose, cycle_verdict, fill_cycle_tile};
use tilt3d_shared_types::recording::{
    CONFIG_METADATA_NAME, CONFIG_METADATA_TOML_KEY, RAW_ENCODING, RAW_MAP_TILE_TOPIC, RAW_SCAN_TOPIC,
};
use tilt3d_shared_types::{FlatnessVerdict, GridTile, PoseStamped, ScanPacket, TurntableState};
use tilt3d_viz::StampClock;
use tilt3d_viz::raw::{RawWire, decode};
use tilt3d_viz::recording::{CLOCK_METADATA_NAME, CLOCK_METADATA_OFFSET_KEY};

use crate::drive::Progress;
use crate::error::ReplayError;
use crate::outputs::{Recorder, ReplaySummary};

/// The MCAP written next to the map export.
pub const MCAP_FILE: &str = "replay.mcap";

/// The raw channels a replay reads, in a fixed order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Raw {
    Scan,
    Turntable,
    Pose,
    Tile,
    Verdict,
}

impl Raw {
    const ALL: [Raw; 5] = [Raw::Scan, Raw::Turntable, Raw::Pose, Raw::Tile, Raw::Verdict];

    fn topic(self) -> &'static str {
        match self {
            Raw::Scan => <ScanPacket as RawWire>::TOPIC,
            Raw::Turntable => <TurntableState as RawWire>::TOPIC,
            Raw::Pose => <PoseStamped as RawWire>::TOPIC,
            Raw::Tile => <GridTile as RawWire>::TOPIC,
            Raw::Verdict => <FlatnessVerdict as RawWire>::TOPIC,
        }
    }

    /// The schema name this build reads: the iceoryx2 type name, which
    /// carries the wire version.
    fn schema(self) -> &'static str {
        match self {
            Raw::Scan => ScanPacket::schema_name(),
            Raw::Turntable => TurntableState::schema_name(),
            Raw::Pose => PoseStamped::schema_name(),
            Raw::Tile => GridTile::schema_name(),
            Raw::Verdict => FlatnessVerdict::schema_name(),
        }
    }
}

/// The raw content of a recording.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// The robot TOML of the run (the [`CONFIG_METADATA_NAME`] metadata record).
    pub config_toml: Option<String>,
    pub scans: Vec<ScanPacket>,
    pub turntable: Vec<TurntableState>,
    pub poses: Vec<PoseStamped>,
    pub tiles: Vec<GridTile>,
    pub verdicts: Vec<FlatnessVerdict>,
    /// Raw messages dropped because their size is not the type's, by topic.
    pub wrong_size: BTreeMap<String, u64>,
    /// Messages on other channels (the Foxglove ones), not used.
    pub other_messages: u64,
    /// The recorder's monotonic → unix offset of the log times, if recorded.
    pub clock: Option<StampClock>,
    /// The file ended inside a record (a recording cut off by a power cut):
    /// the bytes read up to the last complete chunk, which is what was used.
    pub truncated_at: Option<usize>,
}

impl Recording {
    /// Dropped raw messages, all topics.
    pub fn wrong_size_total(&self) -> u64 {
        self.wrong_size.values().sum()
    }
}

fn input_error(origin: &str, message: String) -> ReplayError {
    ReplayError::Input { origin: origin.to_string(), message }
}

/// Reads a recording's raw channels (module documentation: what is refused,
/// what is counted).
pub fn read_recording(path: &Path) -> Result<Recording, ReplayError> {
    let bytes = std::fs::read(path).map_err(|e| ReplayError::Io { path: path.to_path_buf(), source: e })?;
    parse_recording(&bytes, &path.display().to_string())
}

/// The largest record (or decompressed chunk) a recording may hold; the
/// recorder's chunks are 4 MiB. A size read from a damaged file beyond it is
/// refused before anything is allocated.
pub const MAX_RECORD_BYTES: usize = 256 << 20;

/// The records of an MCAP image, read strictly: every chunk's CRC is checked
/// before any of its records is used, the data and summary section CRCs are
/// checked, and no size read from the file is allocated beyond
/// [`MAX_RECORD_BYTES`]. A file that ends inside a record (cut off) yields
/// the records of its complete chunks and then `Truncated(at)`.
struct StrictRecords<'a> {
    rest: &'a [u8],
    consumed: usize,
    reader: ::mcap::sans_io::LinearReader,
}

enum Next<'a> {
    Record(::mcap::records::Record<'a>),
    Truncated(usize),
    End,
}

impl<'a> StrictRecords<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        let options = ::mcap::sans_io::LinearReaderOptions::default()
            .with_record_length_limit(MAX_RECORD_BYTES)
            .with_prevalidate_chunk_crcs(true)
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true);
        Self { rest: bytes, consumed: 0, reader: ::mcap::sans_io::LinearReader::new_with_options(options) }
    }

    /// The next record the replay uses (schemas, channels, messages,
    /// metadata); the others are skipped unparsed.
    fn next(&mut self) -> Result<Next<'static>, String> {
        use ::mcap::sans_io::LinearReadEvent;
        while let Some(event) = self.reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(self.rest.len());
                    self.reader.insert(n).copy_from_slice(&self.rest[..n]);
                    self.reader.notify_read(n);
                    self.rest = &self.rest[n..];
                    self.consumed += n;
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    if !USED_OPCODES.contains(&opcode) {
                        continue;
                    }
                    // The mcap parser reserves a string's declared length
                    // before reading it (up to 4 GiB from 4 bytes of a
                    // damaged file: found by the mcap fuzz target), so the
                    // lengths are checked against the record first.
                    if !lengths_fit(opcode, data) {
                        return Err(format!("a length inside record 0x{opcode:02x} exceeds the record"));
                    }
                    return ::mcap::read::parse_record(opcode, data)
                        .map(|r| Next::Record(r.into_owned()))
                        .map_err(|e| e.to_string());
                }
                Err(::mcap::McapError::UnexpectedEof) => return Ok(Next::Truncated(self.consumed)),
                Err(e) => return Err(e.to_string()),
            }
        }
        Ok(Next::End)
    }
}

/// Schema, Channel, Message and Metadata: the records a replay reads.
const USED_OPCODES: [u8; 4] = [0x03, 0x04, 0x05, 0x0C];

/// Whether every length prefix in record `opcode` (MCAP spec layouts:
/// strings and byte arrays with a u32 length, maps with a u32 byte length)
/// lies within `data`.
fn lengths_fit(opcode: u8, data: &[u8]) -> bool {
    struct Fields<'a>(&'a [u8]);
    impl Fields<'_> {
        fn skip(&mut self, n: usize) -> bool {
            match self.0.get(n..) {
                Some(rest) => {
                    self.0 = rest;
                    true
                }
                None => false,
            }
        }
        fn len(&mut self) -> Option<usize> {
            let b: [u8; 4] = self.0.get(..4)?.try_into().ok()?;
            self.0 = &self.0[4..];
            Some(u32::from_le_bytes(b) as usize)
        }
        /// A string or byte array.
        fn prefixed(&mut self) -> bool {
            self.len().is_some_and(|n| self.skip(n))
        }
        /// A string → string map.
        fn map(&mut self) -> bool {
            let Some(n) = self.len() else { return false };
            let Some(body) = self.0.get(..n) else { return false };
            let mut inner = Fields(body);
            while !inner.0.is_empty() {
                if !(inner.prefixed() && inner.prefixed()) {
                    return false;
                }
            }
            self.skip(n)
        }
    }
    let mut f = Fields(data);
    match opcode {
        0x03 => f.skip(2) && f.prefixed() && f.prefixed() && f.prefixed(),
        0x04 => f.skip(4) && f.prefixed() && f.prefixed() && f.map(),
        0x05 => f.skip(22),
        0x0C => f.prefixed() && f.map(),
        _ => false,
    }
}

/// [`read_recording`] of bytes in memory; `origin` names them in errors.
pub fn parse_recording(bytes: &[u8], origin: &str) -> Result<Recording, ReplayError> {
    let corrupt = |e: String| input_error(origin, format!("not a readable MCAP file (truncated or corrupt): {e}"));
    let mut reader = StrictRecords::new(bytes);
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut channels: HashMap<u16, Option<Raw>> = HashMap::new();
    let mut rec = Recording::default();
    loop {
        let record = match reader.next().map_err(corrupt)? {
            Next::Record(r) => r,
            Next::End => break,
            Next::Truncated(at) => {
                if rec.config_toml.is_none() && rec.scans.is_empty() {
                    return Err(input_error(
                        origin,
                        format!(
                            "not a readable MCAP file (truncated or corrupt): it ends at byte {at} before any complete chunk"
                        ),
                    ));
                }
                tracing::warn!(
                    origin,
                    bytes = bytes.len(),
                    scans = rec.scans.len(),
                    "recording is cut off (ends inside a record): replaying up to its last complete chunk"
                );
                rec.truncated_at = Some(at);
                break;
            }
        };
        match record {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(c) => {
                let raw = Raw::ALL.into_iter().find(|r| r.topic() == c.topic);
                if let Some(r) = raw {
                    let (name, _) = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                    if name != r.schema() || c.message_encoding != RAW_ENCODING {
                        return Err(input_error(
                            origin,
                            format!(
                                "channel {} has schema `{name}` and encoding `{}`; this replay reads schema `{}` \
                                 encoding `{RAW_ENCODING}` (a recording of another wire version?)",
                                c.topic,
                                c.message_encoding,
                                r.schema()
                            ),
                        ));
                    }
                }
                channels.insert(c.id, raw);
            }
            Record::Message { header, data } => match channels.get(&header.channel_id) {
                None => {
                    return Err(input_error(
                        origin,
                        format!("message on channel id {} before its channel record", header.channel_id),
                    ));
                }
                Some(None) => rec.other_messages += 1,
                Some(Some(r)) => {
                    let ok = match r {
                        Raw::Scan => push_pod(&mut rec.scans, &data),
                        Raw::Turntable => push_pod(&mut rec.turntable, &data),
                        Raw::Pose => push_pod(&mut rec.poses, &data),
                        Raw::Tile => push_pod(&mut rec.tiles, &data),
                        Raw::Verdict => push_pod(&mut rec.verdicts, &data),
                    };
                    if !ok {
                        *rec.wrong_size.entry(r.topic().to_string()).or_default() += 1;
                        tracing::warn!(
                            origin,
                            topic = r.topic(),
                            bytes = data.len(),
                            sequence = header.sequence,
                            "raw message of the wrong size dropped"
                        );
                    }
                }
            },
            Record::Metadata(m) if m.name == CONFIG_METADATA_NAME => {
                rec.config_toml = m.metadata.get(CONFIG_METADATA_TOML_KEY).cloned();
            }
            Record::Metadata(m) if m.name == CLOCK_METADATA_NAME => {
                rec.clock = m
                    .metadata
                    .get(CLOCK_METADATA_OFFSET_KEY)
                    .and_then(|v| v.parse().ok())
                    .map(|unix_minus_monotonic_ns| StampClock { unix_minus_monotonic_ns });
            }
            _ => {}
        }
    }
    Ok(rec)
}

fn push_pod<T: RawWire>(out: &mut Vec<T>, data: &[u8]) -> bool {
    decode(data).map(|v| out.push(v)).is_some()
}

/// How the replay's map compares with the recorded one.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Comparison {
    pub tiles_recorded: usize,
    /// Recorded tiles compared cell by cell with the replay's grid.
    pub tiles_compared: usize,
    pub tiles_differing: usize,
    /// Cells (of 10 000 per tile) whose elevation step or obstacle memory differ, summed.
    pub differing_cells: u64,
    /// Tiles whose cut position (the newest pose's cell) differs.
    pub tile_origin_differences: usize,
    pub verdicts_compared: usize,
    pub verdicts_differing: usize,
    /// The scan seq of the first tile or verdict that differs.
    pub first_difference_scan_seq: Option<u64>,
}

impl Comparison {
    /// Every recorded tile and verdict was reproduced (and there was one).
    pub fn matches(&self) -> bool {
        self.tiles_compared > 0
            && self.tiles_differing == 0
            && self.tile_origin_differences == 0
            && self.verdicts_differing == 0
    }
}

/// What a recording replay found besides the [`ReplaySummary`].
#[derive(Debug, Clone, Default)]
pub struct McapReplayReport {
    pub comparison: Comparison,
    pub scans_recorded: usize,
    pub scans_fed: usize,
    /// Recorded scans the live mapper did not map (shed under overload,
    /// or skipped after a restart): no tile, not fed.
    pub scans_not_mapped_live: usize,
    /// Scans mapped degraded (overload) by the recorded verdicts.
    pub degraded_scans: usize,
    pub gate: GateCounters,
    /// Why exact reproduction is not expected (empty: it is).
    pub not_exact_because: Vec<String>,
    /// The replay used the recording's own configuration.
    pub recorded_parameters: bool,
    pub wrong_size_messages: u64,
    /// Seconds of wall time the mapping took, and its speed.
    pub wall_s: f64,
}

impl McapReplayReport {
    pub fn matches_recording(&self) -> bool {
        self.comparison.matches()
    }
}

/// Options of [`replay_mcap`].
#[derive(Debug, Clone, Default)]
pub struct McapOptions {
    /// Replace the recorded configuration (other filter / grid parameters):
    /// the comparison is still reported but not expected to match.
    pub config: Option<RobotConfig>,
    /// Do not write `replay.mcap`.
    pub no_mcap: bool,
}

/// Which recorded scans the live mapper fed, by the tiles (module doc, rule 3).
struct Selection {
    feed: Vec<bool>,
    not_mapped_live: usize,
    notes: Vec<String>,
}

fn select_scans(rec: &Recording) -> Selection {
    let mut notes = Vec::new();
    let restarts = rec.tiles.windows(2).filter(|w| w[1].seq <= w[0].seq).count();
    if restarts > 0 {
        notes.push(format!(
            "the mapper restarted {restarts} time(s) during the recording (tile seq started over): it resumed from \
             a checkpoint this replay does not have"
        ));
    }
    let lost: u64 = rec.tiles.windows(2).filter(|w| w[1].seq > w[0].seq).map(|w| w[1].seq - w[0].seq - 1).sum();
    if lost > 0 {
        notes.push(format!(
            "{lost} map tile(s) missing from the recording (tile seq gaps): the scans there are all fed"
        ));
    }
    // One tile per scan (by its receive stamp): the lowest seq, the tile
    // published right after that scan.
    let mut sorted: Vec<(u64, u64)> = rec.tiles.iter().map(|t| (t.scan_receive_stamp_ns, t.seq)).collect();
    sorted.sort_unstable();
    sorted.dedup_by_key(|t| t.0);
    let first_seq = rec.tiles.first().map(|t| t.seq);
    if let Some(s) = first_seq
        && s != 0
    {
        notes.push(format!(
            "the recording starts after the mapper did (first tile seq {s}): the map it held before is missing"
        ));
    }
    let scan_keys: std::collections::HashSet<u64> = rec.scans.iter().map(|s| s.host_receive_stamp_ns).collect();
    let orphan_tiles = sorted.iter().filter(|t| !scan_keys.contains(&t.0)).count();
    if orphan_tiles > 0 {
        notes.push(format!("{orphan_tiles} recorded tile(s) belong to scans missing from the recording"));
    }
    let mut feed = Vec::with_capacity(rec.scans.len());
    let mut not_mapped_live = 0;
    for s in &rec.scans {
        let k = s.host_receive_stamp_ns;
        let i = sorted.partition_point(|t| t.0 < k);
        let has_tile = sorted.get(i).is_some_and(|t| t.0 == k);
        let fed = if sorted.is_empty() || has_tile {
            // No tiles to go by, or its own tile.
            true
        } else if i == sorted.len() {
            // After the last tile: the recorder outlives the mapper (the
            // launcher stops it last), so a scan mapped live would have
            // its tile here; the mapper stopped before mapping this one.
            false
        } else if i == 0 {
            // Before the first tile: mapped live only if the mapper was running.
            first_seq != Some(0)
        } else {
            // Between two tiles: with consecutive tile seqs the live mapper
            // fed nothing in between, so this scan was shed or skipped.
            sorted[i].1 != sorted[i - 1].1.wrapping_add(1)
        };
        if !fed {
            not_mapped_live += 1;
        }
        feed.push(fed);
    }
    Selection { feed, not_mapped_live, notes }
}

fn same_verdict(a: &FlatnessVerdict, b: &FlatnessVerdict) -> bool {
    a.state == b.state
        && a.degraded == b.degraded
        && a.obstacle_cells == b.obstacle_cells
        && a.unknown_cells == b.unknown_cells
        && a.known_cells == b.known_cells
        && a.worst_gradient_cm.to_bits() == b.worst_gradient_cm.to_bits()
}

/// Replays the recording at `path` into `out` (module documentation).
pub fn replay_mcap(
    path: &Path,
    out: &Path,
    opts: &McapOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<(ReplaySummary, McapReplayReport), ReplayError> {
    let origin = path.display().to_string();
    let rec = read_recording(path)?;
    let recorded_cfg = match &rec.config_toml {
        Some(text) => Some(RobotConfig::from_toml_str(text, &format!("{origin} ({CONFIG_METADATA_NAME})"))?),
        None => None,
    };
    let recorded_parameters = opts.config.is_none() || opts.config == recorded_cfg;
    let (cfg, config_toml) = match (&opts.config, &recorded_cfg) {
        (Some(c), _) => (c.clone(), c.to_toml()),
        (None, Some(c)) => (c.clone(), rec.config_toml.clone().unwrap_or_default()),
        (None, None) => {
            return Err(input_error(
                &origin,
                format!("the recording has no `{CONFIG_METADATA_NAME}` metadata record: pass --config"),
            ));
        }
    };
    let mut report = McapReplayReport {
        scans_recorded: rec.scans.len(),
        recorded_parameters,
        wrong_size_messages: rec.wrong_size_total(),
        ..McapReplayReport::default()
    };
    if let Some(at) = rec.truncated_at {
        report.not_exact_because.push(format!(
            "the recording {origin} is cut off (a complete chunk ends at byte {at}): replayed up to its last complete chunk"
        ));
    }
    if !recorded_parameters {
        report.not_exact_because.push("replayed with other parameters (--config)".to_string());
    }
    if rec.scans.is_empty() {
        return Err(input_error(&origin, format!("the recording has no messages on {RAW_SCAN_TOPIC}")));
    }
    if rec.tiles.is_empty() {
        report.not_exact_because.push(format!("no {RAW_MAP_TILE_TOPIC} messages: nothing to compare"));
    }
    let sel = select_scans(&rec);
    report.not_exact_because.extend(sel.notes.iter().cloned());
    report.scans_not_mapped_live = sel.not_mapped_live;
    if report.wrong_size_messages > 0 {
        report
            .not_exact_because
            .push(format!("{} raw message(s) of the wrong size dropped", report.wrong_size_messages));
    }

    let mut tiles: HashMap<u64, &GridTile> = HashMap::with_capacity(rec.tiles.len());
    for t in &rec.tiles {
        tiles.entry(t.scan_receive_stamp_ns).or_insert(t);
    }
    let mut verdicts: HashMap<u64, &FlatnessVerdict> = HashMap::with_capacity(rec.verdicts.len());
    for v in &rec.verdicts {
        verdicts.entry(v.scan_receive_stamp_ns).or_insert(v);
    }

    let mut mapper = Mapper::new(&cfg)?;
    let mut gate = StateGate::unbounded();
    for s in &rec.turntable {
        gate.queue_turntable(&mut mapper, s);
    }
    for p in &rec.poses {
        gate.queue_pose(&mut mapper, p);
    }
    // The replay's own recording, through the recorder's library: the same
    // Foxglove and raw channels, in time order (states as the gate releases
    // them, then the scan and what the mapper published after it).
    let mut writer = if opts.no_mcap {
        None
    } else {
        let clock = rec.clock.unwrap_or(StampClock::IDENTITY);
        let ctx = foxglove::Context::new();
        let file = tilt3d_viz::Recording::create(&mcap_path(out), &ctx, &config_toml, clock, &Default::default())?;
        let channels = tilt3d_viz::VizChannels::new(&ctx, &cfg, clock)?;
        Some(OutMcap { file, channels, table_next: 0, pose_next: 0, _ctx: ctx })
    };

    let mut recorder = Recorder::new();
    let total = sel.feed.iter().filter(|&&f| f).count();
    let mut cmp = Comparison { tiles_recorded: rec.tiles.len(), ..Comparison::default() };
    let mut replay_tile: Box<GridTile> = Box::new(bytemuck::Zeroable::zeroed());
    let mut cut_tile: Box<GridTile> = Box::new(bytemuck::Zeroable::zeroed());
    let (mut tile_seq, mut verdict_seq, mut degraded_unknown) = (0u64, 0u64, 0usize);
    let started = std::time::Instant::now();
    let mut last_stamp_ns = 0;
    for (scan, _) in rec.scans.iter().zip(&sel.feed).filter(|(_, f)| **f) {
        let key = scan.host_receive_stamp_ns;
        let recorded_verdict = verdicts.get(&key).copied();
        let degraded = match recorded_verdict {
            Some(v) => v.degraded != 0,
            None => {
                degraded_unknown += 1;
                false
            }
        };
        mapper.set_degraded(degraded);
        report.degraded_scans += usize::from(degraded);
        if let Some(w) = writer.as_mut() {
            w.states_until(&rec, scan.last_beam_stamp_ns);
            w.channels.log_scan(scan);
        }
        let mut mapped_last_beam_ns = None;
        if let Some(r) = gate.feed_scan(&mut mapper, scan) {
            mapped_last_beam_ns = Some(r.last_beam_stamp_ns);
            recorder.record(r)?;
            if let Some(w) = writer.as_mut() {
                w.channels.log_scan_report(r);
            }
        }
        report.scans_fed += 1;
        last_stamp_ns = scan.last_beam_stamp_ns;
        if let Some(p) = mapper.latest_pose() {
            recorder.push_path(p.x_m, p.y_m, p.heading_deg);
        }

        // What the live node published after this scan, from the replay.
        let cut = cut_pose(&mapper, mapped_last_beam_ns);
        let has_pose = cut.is_some();
        fill_cycle_tile(&mapper, cut.as_ref(), scan, &mut replay_tile);
        replay_tile.seq = tile_seq;
        let mut v = cycle_verdict(&mapper, cut.as_ref(), Some(scan));
        v.seq = verdict_seq;
        tile_seq += 1;
        verdict_seq += 1;

        // Without a pose neither the live tile nor the replay's has content.
        if let Some(t) = tiles.get(&key).filter(|_| has_pose) {
            replay_tile.stamp_ns = t.stamp_ns;
            cmp.tiles_compared += 1;
            mapper.fill_tile_at_origin(t.origin_m, t.origin_n, &mut cut_tile);
            let differing = cut_tile
                .elevation_steps
                .iter()
                .zip(&t.elevation_steps)
                .zip(cut_tile.obstacle.iter().zip(&t.obstacle))
                .filter(|((a, b), (c, d))| a != b || c != d)
                .count() as u64;
            let origin_differs = (replay_tile.origin_m, replay_tile.origin_n) != (t.origin_m, t.origin_n);
            cmp.tile_origin_differences += usize::from(origin_differs);
            if differing > 0 {
                cmp.tiles_differing += 1;
                cmp.differing_cells += differing;
            }
            if (differing > 0 || origin_differs) && cmp.first_difference_scan_seq.is_none() {
                cmp.first_difference_scan_seq = Some(scan.seq);
            }
        } else {
            replay_tile.stamp_ns = key;
        }
        if let Some(rv) = recorded_verdict {
            v.stamp_ns = rv.stamp_ns;
            cmp.verdicts_compared += 1;
            if !same_verdict(&v, rv) {
                cmp.verdicts_differing += 1;
                cmp.first_difference_scan_seq.get_or_insert(scan.seq);
            }
        } else {
            v.stamp_ns = key;
        }
        if let Some(w) = writer.as_mut() {
            // Published every scan, as the live loop does (without a pose
            // its content is meaningless and not compared).
            w.channels.log_tile(&replay_tile);
            w.channels.log_verdict(&v);
        }
        progress(Progress { scans_done: report.scans_fed, scans_total: total });
    }
    gate.release_all(&mut mapper);
    if let Some(r) = mapper.flush() {
        recorder.record(r)?;
    }
    report.wall_s = started.elapsed().as_secs_f64();
    report.gate = *gate.counters();
    report.comparison = cmp;
    if degraded_unknown > 0 && !rec.verdicts.is_empty() {
        report.not_exact_because.push(format!(
            "{degraded_unknown} fed scan(s) have no recorded verdict: degraded mode unknown, mapped in full"
        ));
    }
    if report.degraded_scans > 0 {
        tracing::info!(
            degraded_scans = report.degraded_scans,
            "the recording has degraded (overload) scans: they are mapped degraded again, as recorded"
        );
    }
    if let Some(mut w) = writer {
        w.states_until(&rec, u64::MAX);
        w.file.finish()?;
    }

    let c = &report.comparison;
    let info = serde_json::json!({
        "kind": "mcap",
        "recorded_parameters": report.recorded_parameters,
        "matches_recording": report.matches_recording(),
        "exact_expected": report.not_exact_because.is_empty(),
        "not_exact_because": report.not_exact_because,
        "comparison": {
            "tiles_recorded": c.tiles_recorded,
            "tiles_compared": c.tiles_compared,
            "tiles_differing": c.tiles_differing,
            "differing_cells": c.differing_cells,
            "tile_origin_differences": c.tile_origin_differences,
            "verdicts_compared": c.verdicts_compared,
            "verdicts_differing": c.verdicts_differing,
            "first_difference_scan_seq": c.first_difference_scan_seq,
        },
        "recording": {
            "scans": report.scans_recorded,
            "turntable_states": rec.turntable.len(),
            "poses": rec.poses.len(),
            "tiles": rec.tiles.len(),
            "verdicts": rec.verdicts.len(),
            "wrong_size_messages": rec.wrong_size,
            "other_messages": rec.other_messages,
        },
        "scans_fed": report.scans_fed,
        "scans_not_mapped_live": report.scans_not_mapped_live,
        "degraded_scans": report.degraded_scans,
        "state_gate": {
            "late_samples": report.gate.late_samples,
            "early_release_scans": report.gate.early_release_scans,
        },
        "mcap": (!opts.no_mcap).then_some(MCAP_FILE),
    });
    let title = format!("replay of {}", path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default());
    let summary = recorder.finish(&mapper, path, out, &title, last_stamp_ns, info)?;
    tracing::info!(
        scans = report.scans_fed,
        scans_per_s = report.scans_fed as f64 / report.wall_s.max(1e-9),
        matches_recording = report.matches_recording(),
        differing_cells = report.comparison.differing_cells,
        "recording replayed"
    );
    Ok((summary, report))
}

/// The replay's MCAP being written.
struct OutMcap {
    file: tilt3d_viz::Recording,
    channels: tilt3d_viz::VizChannels,
    table_next: usize,
    pose_next: usize,
    _ctx: std::sync::Arc<foxglove::Context>,
}

impl OutMcap {
    /// Logs the recorded states up to `bound_ns` not yet logged, in stream order.
    fn states_until(&mut self, rec: &Recording, bound_ns: u64) {
        while let Some(s) = rec.turntable.get(self.table_next).filter(|s| s.stamp_ns <= bound_ns) {
            self.channels.log_turntable(s);
            self.table_next += 1;
        }
        while let Some(p) = rec.poses.get(self.pose_next).filter(|p| p.stamp_ns <= bound_ns) {
            self.channels.log_pose(p);
            self.pose_next += 1;
        }
    }
}

/// The path of the replay's MCAP inside `out`.
pub fn mcap_path(out: &Path) -> PathBuf {
    out.join(MCAP_FILE)
}
