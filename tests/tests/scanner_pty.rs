//! The real LMS291 driver against the virtual LMS291 on a real pty.
//!
//! Every test compares what the driver delivered with what the device
//! recorded as sent, so a test fails if scans are lost, duplicated, corrupt
//! or mis-stamped.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::SerialPort;
use tilt3d_config::ScannerConfig;
use tilt3d_scanner::clock::transfer_time_ns;
use tilt3d_scanner::codec::{
    self, Baud, CONFIG_BLOCK_BYTES, ModeSwitchResult, Reply, ScanGeometry, ValueUnit, config_offset, parse_telegram,
};
use tilt3d_scanner::schedule::QuerySchedule;
use tilt3d_scanner::stream::{DecoderEvent, Direction, StreamDecoder};
use tilt3d_scanner::{Lms291Driver, RunEvent, ScannerCounters, monotonic_ns};
use tilt3d_shared_types::{LMS_REVOLUTION_NS, RangeUnit, ScanPacket};
use tilt3d_sim_devices::host_line::UsbSerialAdapter;
use tilt3d_sim_devices::lms291::{
    FACTORY_CONFIG, FaultConfig, Lms291Handle, SentScan, TestPattern, VirtualLms291, VirtualLmsConfig,
};

/// The pty tests measure timing, so they run one at a time: on two cores,
/// parallel device threads delay each other by milliseconds.
fn serial() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

fn device(dir: &Path, tweak: impl FnOnce(&mut VirtualLmsConfig)) -> VirtualLms291 {
    let mut cfg = VirtualLmsConfig::new(dir.join("lms291"));
    cfg.record_scans = true;
    tweak(&mut cfg);
    VirtualLms291::start(cfg, Box::new(TestPattern::new())).expect("virtual LMS291 starts")
}

fn driver_cfg(link: &Path) -> ScannerConfig {
    ScannerConfig {
        device: link.to_path_buf(),
        baud: 500_000,
        reconnect_min_ms: 50,
        reconnect_max_ms: 200,
        ..ScannerConfig::default()
    }
}

struct Running {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<(Vec<ScanPacket>, ScannerCounters)>,
}

fn run_driver(cfg: ScannerConfig) -> Running {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let thread = std::thread::spawn(move || {
        let mut d = Lms291Driver::new(cfg).expect("valid config");
        let mut scans = Vec::new();
        let mut last = ScannerCounters::default();
        d.run(&s, |ev| match ev {
            RunEvent::Scan { packet, counters } => {
                scans.push(*packet);
                last = *counters;
            }
            RunEvent::Idle { counters } | RunEvent::Fault { counters, .. } => last = *counters,
        });
        (scans, last)
    });
    Running { stop, thread }
}

impl Running {
    fn finish(self) -> (Vec<ScanPacket>, ScannerCounters) {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().expect("driver thread")
    }
}

/// Waits until the device has sent `n` scans in all (or `timeout` passed).
fn wait_sent(h: &Lms291Handle, n: u64, timeout: Duration) {
    let t0 = Instant::now();
    while h.stats().scans_sent < n && t0.elapsed() < timeout {
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The delivered ranges equal the sent values (TestPattern has no no-echo codes).
fn same_scan(p: &ScanPacket, s: &SentScan) -> bool {
    p.ranges() == s.values.as_slice()
}

/// The sent scan each delivered scan is, matched in order (a delivered scan
/// may skip sent ones, never go back); panics on one the device never sent.
fn sent_in_order<'a>(scans: &[ScanPacket], sent: &'a [SentScan]) -> Vec<&'a SentScan> {
    let mut i = 0;
    scans
        .iter()
        .map(|p| {
            while i < sent.len() && !same_scan(p, &sent[i]) {
                i += 1;
            }
            assert!(i < sent.len(), "scan seq {} matches nothing the device sent", p.seq);
            i += 1;
            &sent[i - 1]
        })
        .collect()
}

/// Percentile `q` (0..1) of `v`, by rank.
fn percentile(v: &[i64], q: f64) -> i64 {
    let mut v = v.to_vec();
    v.sort_unstable();
    v[((v.len() - 1) as f64 * q) as usize]
}

#[test]
fn init_at_9600_switches_to_500k_and_scans_flow_at_25_hz() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    // A large latency, so that a model that ignored it would be 3 ms off.
    let dev = device(dir.path(), |c| c.response_latency_us = 3000);
    let h = dev.handle();
    let mut cfg = driver_cfg(h.link_path());
    cfg.response_latency_us = 3000;
    let run = run_driver(cfg);
    // Wait for the first scan, then measure over 3 s.
    wait_sent(&h, 1, Duration::from_secs(5));
    std::thread::sleep(Duration::from_secs(3));
    let snap = h.snapshot();
    let (scans, counters) = run.finish();

    // The init sequence a real LMS291 needs: status at 9600, then 20 48.
    let reqs = h.received_requests();
    assert_eq!(reqs[0], vec![0x02, 0x00, 0x01, 0x00, 0x31, 0x15, 0x12], "first request: status at 9600");
    assert!(reqs.iter().any(|r| r == &[0x02, 0x00, 0x02, 0x00, 0x20, 0x48, 0x58, 0x08]), "switch to 500 k");
    assert_eq!(snap.baud, Baud::B500000);
    assert_eq!(snap.unit, ValueUnit::Cm);

    // ~25 Hz: scans over the measured window (first to last receive stamp).
    assert!(scans.len() > 60, "{} scans", scans.len());
    let span_s = (scans.last().unwrap().host_receive_stamp_ns - scans[0].host_receive_stamp_ns) as f64 * 1e-9;
    let rate = (scans.len() - 1) as f64 / span_s;
    // The fixed-rate 40 ms cycle gives 25.0 Hz (24.5–25 measured on an idle
    // machine); a cycle restarted after each reply would give ~15 Hz. The
    // margin below 25 is for a machine loaded by other builds.
    assert!((21.0..=25.5).contains(&rate), "scan rate {rate:.2} Hz");
    // The query cycle itself: requests on a 40 ms grid phase-locked to the
    // mirror (scanner::schedule). The median request period is the cycle,
    // and the replies come back in the lock's two phases (lead + tail and
    // lead + 13.33 ms + tail after their requests); a free-running cycle
    // drifts through every wait from 17.6 to 44.3 ms and slips whenever its
    // request lands just after a completion.
    let requests: Vec<u64> =
        scans.iter().map(|p| p.request_stamp_ns().expect("query mode stamps its request")).collect();
    let mut periods: Vec<u64> = requests.windows(2).map(|w| w[1] - w[0]).collect();
    periods.sort_unstable();
    let median_period = periods[periods.len() / 2];
    assert!(median_period.abs_diff(40_000_000) < 200_000, "median request period {median_period} ns");
    let tail_ns = 3_000_000 + transfer_time_ns(732, 500_000);
    let grid_ns = 2 * LMS_REVOLUTION_NS;
    let lead_ns = QuerySchedule::new(40_000_000, grid_ns, tail_ns).lead_ns();
    let phases_us = [(lead_ns + tail_ns) / 1000, (lead_ns + grid_ns / 2 + tail_ns) / 1000];
    let in_phase =
        scans.iter().filter(|p| phases_us.iter().any(|&w| u64::from(p.reply_wait_us).abs_diff(w) < 1_000)).count();
    let in_phase_share = in_phase as f64 / scans.len() as f64;
    // Idle: > 80 %; a drifting cycle: ~10 % (2 ms windows in a 27 ms
    // spread). The margin is for a machine loaded by parallel builds.
    assert!(in_phase_share > 0.4, "{:.0} % of replies in the locked phases {phases_us:?} µs", in_phase_share * 100.0);
    eprintln!(
        "median request period {median_period} ns, {:.0} % of replies in the locked phases {phases_us:?} µs, slips {}",
        in_phase_share * 100.0,
        counters.cycle_slips
    );

    // Every delivered scan is one the device sent, in order. Its stamps
    // follow the timestamp model: the device began sending `latency` after
    // the last beam, so last_beam must equal tx_start − latency (the
    // device thread's own scheduling delay after the true last beam is not
    // the driver's error; it is reported below).
    let sent = h.sent_scans();
    let mut model_err_ns = Vec::new();
    let mut truth_err_ns = Vec::new();
    for (p, s) in scans.iter().zip(sent_in_order(&scans, &sent)) {
        model_err_ns.push((p.last_beam_stamp_ns as i64 - (s.tx_start_ns as i64 - 3_000_000)).abs());
        truth_err_ns.push((p.last_beam_stamp_ns as i64 - s.last_beam_stamp_ns as i64).abs());
        assert_eq!(
            p.last_beam_stamp_ns - p.first_beam_stamp_ns,
            s.last_beam_stamp_ns - s.first_beam_stamp_ns,
            "interlace span"
        );
        assert_eq!((p.value_count, p.interlace, p.resolution_cdeg, p.start_angle_cdeg), (361, 2, 50, -9000));
        assert_eq!(p.unit, RangeUnit::Centimetre as u8);
    }
    // Scheduling jitter of the two threads (device pacing, host wake-up)
    // adds milliseconds to single stamps on a loaded machine; the model
    // itself must hold for the bulk: median < 1 ms (a missing latency term
    // would be 3 ms off, a missing transfer time 14.6 ms).
    let (m50, m90) = (percentile(&model_err_ns, 0.5), percentile(&model_err_ns, 0.9));
    let (t50, t90) = (percentile(&truth_err_ns, 0.5), percentile(&truth_err_ns, 0.9));
    eprintln!(
        "rate {rate:.2} Hz; last-beam stamp error vs model: median {m50} ns, p90 {m90} ns; vs true beam: median {t50} ns, p90 {t90} ns"
    );
    assert!(m50 < 1_000_000, "stamp error vs model: median {m50} ns, p90 {m90} ns");
    assert!(t50 < 1_500_000, "stamp error vs the true last beam: median {t50} ns");
    assert_eq!(counters.inits, 1);
    assert_eq!(counters.crc_failures + counters.stalls + counters.device_lost, 0, "{counters:?}");
    // seq has no gaps.
    assert!(scans.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    // Clean stop put the device back to 9600 and on-request mode.
    assert_eq!(h.snapshot().baud, Baud::B9600);
}

/// A USB–RS-422 adapter as shipped (FTDI: 62-byte packets, 16 ms latency
/// timer) at 500 kbaud holds the last 50 bytes of every scan for up to
/// 16 ms. The cycle must still hold 40 ms, and the stamps must still match
/// the true beams: the timestamp model takes the wire time from the reads'
/// envelope (scanner::clock::ArrivalLog), not from the read that completed
/// the telegram, and the next request goes out on time while a held tail is
/// still on its way (scanner::driver, "Query cycle").
#[test]
fn behind_a_16_ms_usb_adapter_the_cycle_holds_and_stamps_stay_within_1_ms() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let dev = device(dir.path(), |c| c.line.adapter = Some(UsbSerialAdapter::FTDI_DEFAULT));
    let h = dev.handle();
    let run = run_driver(driver_cfg(h.link_path()));
    wait_sent(&h, 1, Duration::from_secs(5));
    std::thread::sleep(Duration::from_secs(4));
    let (scans, counters) = run.finish();

    assert!(scans.len() > 80, "{} scans", scans.len());
    let span_s = (scans.last().unwrap().host_receive_stamp_ns - scans[0].host_receive_stamp_ns) as f64 * 1e-9;
    let rate = (scans.len() - 1) as f64 / span_s;
    let sent = h.sent_scans();
    let mut truth_err_ns = Vec::new();
    let mut held_ns = Vec::new();
    for (p, s) in scans.iter().zip(sent_in_order(&scans, &sent)) {
        truth_err_ns.push(p.last_beam_stamp_ns as i64 - s.last_beam_stamp_ns as i64);
        // How long after the wire the completing read came: the adapter's hold.
        held_ns.push(p.host_receive_stamp_ns as i64 - s.tx_end_ns as i64);
    }
    let abs: Vec<i64> = truth_err_ns.iter().map(|e| e.abs()).collect();
    let (t50, t90) = (percentile(&abs, 0.5), percentile(&abs, 0.9));
    let (h50, h90) = (percentile(&held_ns, 0.5), percentile(&held_ns, 0.9));
    eprintln!(
        "behind the adapter: {rate:.2} Hz, {} slips, {} early requests in {} requests; \
         completing read after the wire: median {h50} ns, p90 {h90} ns; \
         last-beam stamp vs the true beam: median |e| {t50} ns, p90 {t90} ns, earliest {} ns",
        counters.cycle_slips,
        counters.early_requests,
        counters.requests,
        truth_err_ns.iter().min().unwrap()
    );
    // The adapter really held the tails (else this test proves nothing).
    assert!(h90 > 10_000_000, "completing reads only {h90} ns after the wire: no adapter hold");
    // The stamps: a model that trusted the completing read would be ~15 ms
    // late. The margin on p90 is for a machine loaded by parallel builds.
    assert!(t50 < 1_000_000, "stamp error vs the true last beam: median {t50} ns");
    assert!(t90 < 2_000_000, "stamp error vs the true last beam: p90 {t90} ns");
    // The cycle: the replies that wait longest for their scan end ~49 ms
    // after their request behind the adapter; without the early request every
    // other cycle would slip.
    assert!(counters.early_requests > 0, "{counters:?}");
    assert!(rate > 24.0, "scan rate {rate:.2} Hz");
    assert!(counters.cycle_slips <= 2, "{} slips in {} requests", counters.cycle_slips, counters.requests);
    assert_eq!(
        counters.crc_failures + counters.stalls + counters.device_lost + counters.ack_timeouts,
        0,
        "{counters:?}"
    );
    assert!(scans.windows(2).all(|w| w[1].seq == w[0].seq + 1));
}

#[test]
fn unit_is_changed_through_installation_mode_only_when_it_differs() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let dev = device(dir.path(), |c| c.initial_config[config_offset::UNIT] = 1);
    let h = dev.handle();
    let run = run_driver(driver_cfg(h.link_path()));
    wait_sent(&h, 5, Duration::from_secs(5));
    let (scans, _) = run.finish();
    let reqs = h.received_requests();
    let install =
        codec::Request::SwitchMode(codec::ModeSwitch::Installation(codec::DEFAULT_PASSWORD)).frame(0).unwrap();
    assert!(reqs.iter().any(|r| r.as_slice() == install.as_bytes()), "installation mode entered");
    let writes: Vec<_> = reqs.iter().filter(|r| r[4] == 0x77).collect();
    assert_eq!(writes.len(), 1);
    // Read-modify-write: only c[6] changed.
    let mut want = FACTORY_CONFIG;
    want[config_offset::UNIT] = 0;
    assert_eq!(&writes[0][5..5 + CONFIG_BLOCK_BYTES], &want[..]);
    assert_eq!(h.snapshot().unit, ValueUnit::Cm);
    assert!(!scans.is_empty() && scans.iter().all(|p| p.unit == RangeUnit::Centimetre as u8));

    // A second start finds cm already: no further EEPROM write.
    let run = run_driver(driver_cfg(h.link_path()));
    let before = h.stats().scans_sent;
    wait_sent(&h, before + 3, Duration::from_secs(5));
    run.finish();
    assert_eq!(h.received_requests().iter().filter(|r| r[4] == 0x77).count(), 1);
}

#[test]
fn with_10_percent_corrupt_telegrams_only_and_all_good_scans_are_delivered() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let dev = device(dir.path(), |c| c.faults = FaultConfig { scan_crc_corrupt_rate: 0.10, ..FaultConfig::default() });
    let h = dev.handle();
    // This test is about CRC failures: a device thread starved on a loaded
    // machine must not turn a good telegram into a "cut short" one.
    let run = run_driver(ScannerConfig { inter_byte_timeout_ms: 300, ..driver_cfg(h.link_path()) });
    wait_sent(&h, 150, Duration::from_secs(15));
    let (scans, counters) = run.finish();
    let sent = h.sent_scans();
    let good: Vec<&SentScan> = sent.iter().filter(|s| !s.crc_corrupted).collect();
    let bad = sent.len() - good.len();
    assert!(sent.len() >= 150 && bad >= 5, "{} sent, {bad} corrupted", sent.len());
    // Exactly the good ones, in order: none missing, none extra, no corrupt one.
    assert_eq!(
        scans.len(),
        good.len(),
        "delivered {} of {} good ({bad} corrupted), {counters:?}",
        scans.len(),
        good.len()
    );
    for (p, s) in scans.iter().zip(&good) {
        assert!(same_scan(p, s), "seq {} differs from sent scan {}", p.seq, s.scan_index);
    }
    // Each corrupted telegram was rejected (as a CRC failure, or as cut
    // short if the device thread stalled mid-telegram beyond the gap).
    assert!((counters.crc_failures + counters.short_telegrams) as usize >= bad, "{counters:?}");
    assert!(counters.crc_failures as usize <= bad, "{counters:?}");
}

#[test]
fn device_pulled_away_and_back_resumes_within_1_s() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let dev = device(dir.path(), |_| {});
    let h = dev.handle();
    let run = run_driver(driver_cfg(h.link_path()));
    wait_sent(&h, 10, Duration::from_secs(5));
    h.disappear();
    assert!(!h.link_path().exists());
    std::thread::sleep(Duration::from_millis(1500));
    let back_ns = monotonic_ns();
    h.reappear();
    let t1 = Instant::now();
    while !h.sent_scans().iter().any(|s| s.power_cycle == 1) && t1.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(300));
    let (scans, counters) = run.finish();
    let first_after =
        scans.iter().find(|p| p.host_receive_stamp_ns > back_ns).expect("scans after the device came back");
    let delay_ms = (first_after.host_receive_stamp_ns - back_ns) as f64 * 1e-6;
    assert!(delay_ms < 1000.0, "resumed after {delay_ms:.0} ms");
    assert_eq!(counters.inits, 2, "{counters:?}");
    assert!(counters.device_lost >= 1 && counters.init_failures >= 1, "{counters:?}");
    // The scans after the return came from the re-powered device.
    assert!(scans.iter().filter(|p| p.host_receive_stamp_ns > back_ns).count() >= 5);
}

#[test]
fn stalled_device_is_reinitialised_when_it_answers_again() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let dev = device(dir.path(), |_| {});
    let h = dev.handle();
    let run = run_driver(driver_cfg(h.link_path()));
    wait_sent(&h, 10, Duration::from_secs(5));
    h.stall_for(Duration::from_millis(1500));
    let stall_end_ns = monotonic_ns() + 1_500_000_000;
    std::thread::sleep(Duration::from_millis(3000));
    let (scans, counters) = run.finish();
    let first_after = scans.iter().find(|p| p.host_receive_stamp_ns > stall_end_ns).expect("scans after the stall");
    let delay_ms = (first_after.host_receive_stamp_ns - stall_end_ns) as f64 * 1e-6;
    assert!(delay_ms < 1000.0, "resumed {delay_ms:.0} ms after the stall ended");
    assert!(counters.stalls >= 1 && counters.ack_timeouts >= 1, "{counters:?}");
    assert!(counters.inits >= 2, "{counters:?}");
}

// ---------------------------------------------------------------- peers

/// A minimal host: raw bytes out, ACK + telegrams back.
struct Host {
    port: serialport::TTYPort,
    dec: StreamDecoder,
}

#[derive(Debug)]
enum Got {
    Ack,
    Nak,
    Telegram(Vec<u8>),
}

impl Host {
    fn open(link: &Path) -> Self {
        let port =
            serialport::new(link.to_string_lossy(), 9600).timeout(Duration::from_millis(20)).open_native().unwrap();
        let _ = port.clear(serialport::ClearBuffer::All);
        let mut dec = StreamDecoder::new(Direction::FromDevice);
        dec.set_ack_wanted(true);
        Self { port, dec }
    }

    /// Everything until `within` passes with nothing new.
    fn collect(&mut self, within: Duration, until: impl Fn(&[Got]) -> bool) -> Vec<Got> {
        let mut got = Vec::new();
        let end = Instant::now() + within;
        let mut buf = [0u8; 512];
        while Instant::now() < end && !until(&got) {
            let n = std::io::Read::read(&mut self.port, &mut buf).unwrap_or_default();
            let mut input: &[u8] = &buf[..n];
            while let Some(ev) = self.dec.decode(&mut input) {
                match ev {
                    DecoderEvent::Ack => got.push(Got::Ack),
                    DecoderEvent::Nak => got.push(Got::Nak),
                    DecoderEvent::Telegram(t) => got.push(Got::Telegram(t.bytes().to_vec())),
                    DecoderEvent::Rejected(c) => panic!("device sent a bad telegram: {c:?}"),
                }
            }
        }
        got
    }

    /// Sends `req` and returns the reply telegram with response code `code`,
    /// checking that an ACK came before it and no NAK at all.
    fn ask(&mut self, req: &[u8], code: u8) -> Vec<u8> {
        std::io::Write::write_all(&mut self.port, req).unwrap();
        let got =
            self.collect(Duration::from_secs(3), |g| g.iter().any(|x| matches!(x, Got::Telegram(t) if t[4] == code)));
        let ack =
            got.iter().position(|g| matches!(g, Got::Ack)).unwrap_or_else(|| panic!("no ACK for {req:02X?}: {got:?}"));
        let reply = got
            .iter()
            .position(|g| matches!(g, Got::Telegram(t) if t[4] == code))
            .unwrap_or_else(|| panic!("no 0x{code:02X} reply for {req:02X?}: {got:?}"));
        assert!(ack < reply, "ACK must precede the reply");
        assert!(!got.iter().any(|g| matches!(g, Got::Nak)));
        let Got::Telegram(t) = &got[reply] else { unreachable!() };
        t.clone()
    }
}

fn peer_telegrams(peer: &str) -> Vec<Vec<u8>> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/lms-telegrams/peer_host_telegrams.txt");
    std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter_map(|l| l.strip_prefix(peer)?.trim().to_string().into())
        .map(|h: String| (0..h.len()).step_by(2).map(|i| u8::from_str_radix(&h[i..i + 2], 16).unwrap()).collect())
        .collect()
}

fn reply_of(t: &[u8]) -> Reply<'_> {
    let tel = parse_telegram(t).unwrap();
    assert_eq!(tel.address(), 0x80, "reply address 0x80");
    assert_eq!(*t.iter().rev().nth(2).unwrap(), 0x10, "status byte 0x10");
    // Reply borrows `t` through the telegram.
    Reply::decode(&parse_telegram(t).unwrap()).unwrap()
}

/// Answers one peer request as a real LMS291 would; returns a baud to switch the host to.
fn check_peer_reply(host: &mut Host, req: &[u8], rate: &mut Baud) {
    let cmd = req[4];
    let t = host.ask(req, if cmd == 0x10 { 0x91 } else { cmd | 0x80 });
    match (cmd, reply_of(&t)) {
        (0x20, Reply::ModeSwitched { result, .. }) => {
            assert_eq!(result, ModeSwitchResult::Accepted, "{req:02X?}");
            if let Some(b) = Baud::from_mode_code(req[5]) {
                // A0 came at the old rate; the device talks at the new one now.
                host.port.set_baud_rate(b.bits_per_second()).unwrap();
                *rate = b;
            }
            if req[5] == 0x24 {
                // Streaming: B0 telegrams follow without ACK bytes.
                let got = host.collect(Duration::from_secs(3), |g| g.iter().any(|x| matches!(x, Got::Telegram(_))));
                let Some(Got::Telegram(b0)) = got.iter().find(|g| matches!(g, Got::Telegram(_))) else {
                    panic!("no stream: {got:?}")
                };
                assert!(!got.iter().any(|g| matches!(g, Got::Ack)), "no ACK before streamed B0");
                let Reply::Scan(s) = reply_of(b0) else { panic!("stream carries no B0") };
                assert_eq!(s.value_count(), 361);
            }
        }
        (0x31, Reply::Status(s)) => {
            assert_eq!(s.variant().geometry(), Some(ScanGeometry::DEFAULT));
            assert_eq!(s.baud(), Some(*rate));
            assert!(matches!(s.operating_mode(), 0x25 | 0x24 | 0x00));
            assert_eq!(s.data().len(), 152);
        }
        (0x3A, Reply::Type { type_string, .. }) => {
            assert!(String::from_utf8_lossy(type_string).contains("LMS291;S05"));
            assert_eq!(type_string.len(), 21);
        }
        (0x74, Reply::Config { block, .. }) => assert_eq!(block.bytes().len(), 34),
        (0x77, Reply::ConfigWritten { accepted, block, .. }) => {
            assert!(accepted);
            assert_eq!(block.bytes(), &req[5..5 + 34], "F7 echoes the block now in effect");
        }
        (0x3B, Reply::Variant { accepted, variant, .. }) => {
            assert!(accepted);
            assert_eq!(variant.geometry(), Some(ScanGeometry::DEFAULT));
        }
        (c, r) => panic!("request 0x{c:02X} answered with {r:?}"),
    }
}

#[test]
fn every_peer_host_telegram_is_answered_like_an_lms291() {
    let _serial = serial();
    for peer in ["SICKTOOLBOX", "MRPT"] {
        let dir = tempfile::tempdir().unwrap();
        let dev = device(dir.path(), |_| {});
        let mut host = Host::open(dev.link_path());
        // The power-on telegram arrives unprompted at 9600.
        let got = host.collect(Duration::from_millis(300), |g| !g.is_empty());
        assert!(matches!(got.first(), Some(Got::Telegram(t)) if t[4] == 0x90), "{peer}: power-on 90: {got:?}");
        let mut rate = Baud::B9600;
        let reqs = peer_telegrams(peer);
        assert!(reqs.len() >= 8, "{peer}");
        for req in &reqs {
            check_peer_reply(&mut host, req, &mut rate);
        }
        let snap = dev.handle().snapshot();
        match peer {
            "SICKTOOLBOX" => assert_eq!((snap.baud, snap.streaming), (Baud::B9600, false)),
            _ => assert_eq!((snap.baud, snap.streaming, snap.unit), (Baud::B9600, true, ValueUnit::Cm)),
        }
    }
}

#[test]
fn bad_crc_gets_a_lone_nak_and_unknown_commands_get_92() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let dev = device(dir.path(), |c| c.power_on_telegram = false);
    let mut host = Host::open(dev.link_path());
    // §1.2's published wrong telegram: 20 48 with the CRC of 20 40.
    std::io::Write::write_all(&mut host.port, &[0x02, 0x00, 0x02, 0x00, 0x20, 0x48, 0x50, 0x08]).unwrap();
    let got = host.collect(Duration::from_millis(300), |_| false);
    assert!(matches!(got.as_slice(), [Got::Nak]), "{got:?}");
    assert_eq!(dev.handle().snapshot().baud, Baud::B9600, "a NAKed request changes nothing");
    // A well-framed unknown command: 06, then 92.
    let mut req = [0u8; 8];
    let n = codec::encode_telegram(0x00, 0x55, &[], &mut req).unwrap();
    let t = host.ask(&req[..n], 0x92);
    assert!(matches!(reply_of(&t), Reply::IncorrectCommand { status: 0x10 }));
    // Reset: 06, 91, then 90 after the restart.
    let _ = host.ask(&[0x02, 0x00, 0x01, 0x00, 0x10, 0x34, 0x12], 0x91);
    let got = host.collect(Duration::from_secs(2), |g| !g.is_empty());
    assert!(matches!(got.first(), Some(Got::Telegram(t)) if t[4] == 0x90), "{got:?}");
}

// ---------------------------------------------------------------- the process

#[test]
fn scanner_process_publishes_scans_and_heartbeats_and_stops_cleanly() {
    use tilt3d_common::ipc::Ipc;
    use tilt3d_shared_types::{Heartbeat, services};
    use tilt3d_tests::{ChildGuard, TestGroup, bin};

    let _serial = serial();
    let group = TestGroup::new("scanner");
    let dev = device(group.dir.path(), |_| {});
    let h = dev.handle();
    let config = group.write_config("[scanner]\nbaud = 500000\nreconnect_min_ms = 50\nreconnect_max_ms = 200\n");
    let ipc = Ipc::new("scanner_test", &group.ipc).unwrap();
    let scans = ipc.consumer::<ScanPacket>(services::SCAN).unwrap();
    let beats = ipc.consumer::<Heartbeat>(services::HEARTBEAT).unwrap();
    let mut child = ChildGuard::spawn(
        "tilt3d-scanner",
        std::process::Command::new(bin("tilt3d-scanner"))
            .arg("--config")
            .arg(&config)
            .arg("--device")
            .arg(h.link_path())
            .env("RUST_LOG", "warn"),
    );
    let mut got = Vec::new();
    let mut last_beat = None;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(8) && got.len() < 40 {
        while let Some(p) = scans.next().unwrap() {
            got.push(p);
        }
        while let Some(b) = beats.next().unwrap() {
            last_beat = Some(b);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.signal(15);
    let status = child.wait_timeout(Duration::from_secs(5)).expect("tilt3d-scanner exits on SIGTERM");
    assert!(status.success(), "exit status {status:?}");

    assert!(got.len() >= 40, "{} scans received over iceoryx2", got.len());
    assert!(got.windows(2).all(|w| w[1].seq == w[0].seq + 1), "gap in seq");
    let sent = h.sent_scans();
    for p in &got {
        assert!(sent.iter().any(|s| same_scan(p, s)), "scan {} was never sent by the device", p.seq);
        assert!(p.publish_stamp_ns >= p.host_receive_stamp_ns && p.host_receive_stamp_ns > p.last_beam_stamp_ns);
    }
    let beat = last_beat.expect("a heartbeat");
    assert_eq!(tilt3d_shared_types::name_str(&beat.role), "scanner");
    assert!(beat.counter("scans").unwrap_or(0) > 0, "{:?}", beat.counters().collect::<Vec<_>>());
    // The clean stop returned the device to 9600 and on-request mode.
    let snap = h.snapshot();
    assert_eq!((snap.baud, snap.streaming), (Baud::B9600, false));
}

#[test]
fn continuous_mode_streams_every_scan_at_37_5_hz() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let dev = device(dir.path(), |_| {});
    let h = dev.handle();
    let run =
        run_driver(ScannerConfig { mode: tilt3d_config::AcquisitionMode::Continuous, ..driver_cfg(h.link_path()) });
    wait_sent(&h, 1, Duration::from_secs(5));
    std::thread::sleep(Duration::from_secs(2));
    let (scans, counters) = run.finish();
    assert!(h.received_requests().iter().any(|r| r == &[0x02, 0x00, 0x02, 0x00, 0x20, 0x24, 0x34, 0x08]));
    let span_s = (scans.last().unwrap().host_receive_stamp_ns - scans[0].host_receive_stamp_ns) as f64 * 1e-9;
    let rate = (scans.len() - 1) as f64 / span_s;
    // 0.5° = 2 revolutions at 75 Hz; 14.6 ms on the wire fits (§4.4): 37.5 Hz.
    assert!((33.0..=37.6).contains(&rate), "stream rate {rate:.2} Hz, {counters:?}");
    let sent = h.sent_scans();
    assert!(sent.iter().all(|s| s.streamed), "only streamed B0s");
    let mut i = 0;
    for p in &scans {
        while i < sent.len() && !same_scan(p, &sent[i]) {
            i += 1;
        }
        assert!(i < sent.len(), "scan {} was not sent", p.seq);
        i += 1;
    }
    // The clean stop ended the stream.
    assert!(!h.snapshot().streaming);
}

#[test]
fn byte_faults_and_garbage_never_become_scans() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let faults =
        FaultConfig { corrupt_byte_rate: 2e-4, drop_byte_rate: 2e-4, garbage_rate: 0.2, ..FaultConfig::default() };
    let dev = device(dir.path(), |c| c.faults = faults);
    let h = dev.handle();
    let run = run_driver(driver_cfg(h.link_path()));
    wait_sent(&h, 120, Duration::from_secs(12));
    let (scans, counters) = run.finish();
    let sent = h.sent_scans();
    let damaged = sent.iter().filter(|s| s.byte_faults > 0).count();
    assert!(damaged >= 3, "{damaged} damaged telegrams of {}", sent.len());
    // Every delivered scan is a sent one that crossed the line intact.
    for p in &scans {
        let s = sent.iter().find(|s| same_scan(p, s)).unwrap_or_else(|| panic!("scan {} was never sent", p.seq));
        assert_eq!(s.byte_faults, 0, "scan {} was damaged on the wire but delivered", p.seq);
    }
    // And the intact ones got through (allowing a few lost to a neighbour's damage).
    let intact = sent.iter().filter(|s| s.byte_faults == 0).count();
    eprintln!("{} of {intact} intact scans delivered, {damaged} damaged; {counters:?}", scans.len());
    assert!(scans.len() + 5 >= intact, "{} of {intact} intact scans delivered, {counters:?}", scans.len());
    assert!(counters.crc_failures + counters.short_telegrams > 0, "{counters:?}");
}

#[test]
fn the_device_refuses_what_a_real_lms291_refuses() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let dev = device(dir.path(), |c| c.power_on_telegram = false);
    let mut host = Host::open(dev.link_path());
    let frame = |r: codec::Request<'_>| r.frame(0).unwrap().as_bytes().to_vec();
    // Wrong password: A0 01.
    let t = host.ask(&frame(codec::Request::SwitchMode(codec::ModeSwitch::Installation(*b"WRONG_PW"))), 0xA0);
    assert!(matches!(reply_of(&t), Reply::ModeSwitched { result: ModeSwitchResult::WrongPassword, .. }));
    // 0x77 outside installation mode: F7 00, configuration unchanged.
    let mut block = FACTORY_CONFIG;
    block[config_offset::UNIT] = 1;
    let t = host.ask(&frame(codec::Request::WriteConfig(&block)), 0xF7);
    assert!(
        matches!(reply_of(&t), Reply::ConfigWritten { accepted: false, block: b, .. } if b.bytes() == FACTORY_CONFIG)
    );
    // 0.25° needs the 100° field: BB 00 with the variant still in effect.
    let t = host.ask(&frame(codec::Request::SetVariant(codec::Variant { angle_deg: 180, resolution_cdeg: 25 })), 0xBB);
    assert!(
        matches!(reply_of(&t), Reply::Variant { accepted: false, variant, .. } if variant.geometry() == Some(ScanGeometry::DEFAULT))
    );
    // A valid variant change is reported back and used for the next scan.
    let t = host.ask(&frame(codec::Request::SetVariant(codec::Variant { angle_deg: 100, resolution_cdeg: 25 })), 0xBB);
    assert!(matches!(reply_of(&t), Reply::Variant { accepted: true, .. }));
    let t = host.ask(&frame(codec::Request::RequestScan), 0xB0);
    let Reply::Scan(s) = reply_of(&t) else { panic!() };
    assert_eq!(s.value_count(), 401);
}
