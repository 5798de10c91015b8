//! One end of a ping-pong connection, for each transport, and the two loops
//! that drive it: the measuring parent and the echoing child.
//!
//! Every receive blocks in the kernel until the peer's message (iceoryx2:
//! the listener of the same-name event service, woken by the producer's
//! `notify()`; sockets: a blocking `read`) and every wait has a timeout, so
//! a dead peer ends the run with an error instead of hanging it.

use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::ipc::{Consumer, Ipc, Producer};

use super::payload::{Msg, Payload};

/// Sequence number of the connection handshake (never measured).
pub const HANDSHAKE_SEQ: u64 = 0;
/// Sequence number that tells the child to exit.
pub const STOP_SEQ: u64 = u64::MAX;
/// Largest socket frame accepted: a corrupt length must not allocate gigabytes.
const MAX_FRAME_BYTES: usize = 4 << 20;

/// A message as the receiver got it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    pub seq: u64,
    pub send_stamp_ns: u64,
    pub peer_receive_stamp_ns: u64,
    /// When the receiver held a usable message (iceoryx2: the sample in
    /// shared memory; sockets: after the read and, for serde, the decode).
    pub receive_ns: u64,
}

impl Received {
    fn of(m: &impl Msg, receive_ns: u64) -> Self {
        Self {
            seq: m.seq(),
            send_stamp_ns: m.send_stamp_ns(),
            peer_receive_stamp_ns: m.peer_receive_stamp_ns(),
            receive_ns,
        }
    }
}

/// One end of a connection.
pub trait Link {
    /// Produces message `seq` in place (every cell), stamps it and sends it;
    /// returns the send stamp.
    fn send(&mut self, seq: u64, peer_receive_stamp_ns: u64) -> Result<u64>;
    /// Blocks until a message arrives or `timeout` passes (`None`). When
    /// several are queued, returns the newest (the others are stale
    /// handshake messages). A message whose content is wrong is an error.
    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>>;
    /// Bytes of the last message sent on the wire.
    fn message_bytes(&self) -> usize;
}

// ------------------------------------------------------------------ iceoryx2

/// iceoryx2 through the project's own plumbing: [`Producer::publish_with`]
/// loans a sample and the message is produced in place in shared memory (no
/// serialisation, no copy), then sent and notified; the receiver sleeps in
/// the listener of the event service and reads the sample in place.
pub struct IoxLink<P: Payload> {
    producer: Producer<P::Pod>,
    consumer: Consumer<P::Pod>,
}

impl<P: Payload> IoxLink<P> {
    /// Sends on `send_service`, receives on `receive_service`.
    pub fn new(ipc: &Ipc, send_service: &str, receive_service: &str) -> Result<Self> {
        Ok(Self { producer: ipc.producer(send_service)?, consumer: ipc.consumer(receive_service)? })
    }
}

impl<P: Payload> Link for IoxLink<P> {
    fn send(&mut self, seq: u64, peer_receive_stamp_ns: u64) -> Result<u64> {
        let mut stamp = 0;
        self.producer.publish_with(|m| {
            m.produce(seq);
            stamp = monotonic_ns();
            m.set_stamps(stamp, peer_receive_stamp_ns);
        })?;
        Ok(stamp)
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>> {
        let deadline = Instant::now() + timeout;
        loop {
            let mut newest = None;
            let mut corrupt = None;
            self.consumer.drain(|m| {
                let receive_ns = monotonic_ns();
                if !m.verify() {
                    corrupt = Some(m.seq());
                }
                newest = Some(Received::of(m, receive_ns));
            })?;
            if let Some(seq) = corrupt {
                bail!("{}: message {seq} arrived with the wrong content", P::NAME);
            }
            if newest.is_some() {
                return Ok(newest);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            // Sleeps until the producer's notify (or the timeout); the
            // notification itself carries nothing, the sample is drained above.
            self.consumer
                .listener()
                .timed_wait(|_| {}, left)
                .map_err(|e| anyhow::anyhow!("{}: waiting for a notification failed: {e:?}", P::NAME))?;
        }
    }

    fn message_bytes(&self) -> usize {
        core::mem::size_of::<P::Pod>()
    }
}

// ------------------------------------------------------------ socket helpers

/// A received socket message, or the error naming a wrong content.
fn verified<P: Payload>(m: &impl Msg, receive_ns: u64) -> Result<Option<Received>> {
    if !m.verify() {
        bail!("{}: message {} arrived with the wrong content", P::NAME, m.seq());
    }
    Ok(Some(Received::of(m, receive_ns)))
}

fn set_timeout(stream: &UnixStream, current: &mut Option<Duration>, timeout: Duration) -> Result<()> {
    let t = timeout.max(Duration::from_millis(1));
    if *current != Some(t) {
        stream.set_read_timeout(Some(t))?;
        *current = Some(t);
    }
    Ok(())
}

/// Reads exactly `buf`; `Ok(false)` when nothing at all arrived in time.
/// A timeout in the middle of a message is an error (the stream is out of step).
fn read_message(stream: &mut UnixStream, buf: &mut [u8]) -> Result<bool> {
    let mut got = 0;
    while got < buf.len() {
        match stream.read(&mut buf[got..]) {
            Ok(0) => bail!("the peer closed the socket"),
            Ok(n) => got += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) && got == 0 => {
                return Ok(false);
            }
            Err(e) => return Err(e).context("socket read"),
        }
    }
    Ok(true)
}

// --------------------------------------------------- socket + serde (postcard)

/// A Unix stream socket carrying postcard-serialised serde structs with a
/// 4-byte length prefix: what a user writes without shared memory. The
/// sender serialises into a reused buffer; the receiver decodes into a fresh
/// value (serde allocates its `Vec`s, as it does for a user).
pub struct UdsSerdeLink<P: Payload> {
    stream: UnixStream,
    out: P::Serde,
    wbuf: Vec<u8>,
    rbuf: Vec<u8>,
    timeout: Option<Duration>,
}

impl<P: Payload> UdsSerdeLink<P> {
    pub fn new(stream: UnixStream) -> Self {
        Self { stream, out: P::new_serde(), wbuf: Vec::new(), rbuf: Vec::new(), timeout: None }
    }
}

impl<P: Payload> Link for UdsSerdeLink<P> {
    fn send(&mut self, seq: u64, peer_receive_stamp_ns: u64) -> Result<u64> {
        self.out.produce(seq);
        let stamp = monotonic_ns();
        self.out.set_stamps(stamp, peer_receive_stamp_ns);
        let mut buf = std::mem::take(&mut self.wbuf);
        buf.clear();
        buf.extend_from_slice(&[0; 4]);
        let mut buf = postcard::to_extend(&self.out, buf).context("postcard serialise")?;
        let len = (buf.len() - 4) as u32;
        buf[..4].copy_from_slice(&len.to_le_bytes());
        // One write per message: the length and the body wake the reader once.
        self.stream.write_all(&buf).context("socket write")?;
        self.wbuf = buf;
        Ok(stamp)
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>> {
        set_timeout(&self.stream, &mut self.timeout, timeout)?;
        let mut len = [0u8; 4];
        if !read_message(&mut self.stream, &mut len)? {
            return Ok(None);
        }
        let len = u32::from_le_bytes(len) as usize;
        if len > MAX_FRAME_BYTES {
            bail!("{}: frame of {len} bytes announced (limit {MAX_FRAME_BYTES}): stream corrupt", P::NAME);
        }
        self.rbuf.resize(len, 0);
        if !read_message(&mut self.stream, &mut self.rbuf)? {
            bail!("{}: frame of {len} bytes announced but its body did not arrive", P::NAME);
        }
        let m: P::Serde = postcard::from_bytes(&self.rbuf).context("postcard decode")?;
        let receive_ns = monotonic_ns();
        verified::<P>(&m, receive_ns)
    }

    fn message_bytes(&self) -> usize {
        self.wbuf.len()
    }
}

// ------------------------------------------------------- socket + raw bytes

/// The same socket carrying the fixed-layout struct's bytes as they are (no
/// serde): separates what serialisation costs from what the socket costs.
pub struct UdsRawLink<P: Payload> {
    stream: UnixStream,
    out: Box<P::Pod>,
    inbox: Box<P::Pod>,
    timeout: Option<Duration>,
}

impl<P: Payload> UdsRawLink<P> {
    pub fn new(stream: UnixStream) -> Self {
        Self { stream, out: bytemuck::zeroed_box(), inbox: bytemuck::zeroed_box(), timeout: None }
    }
}

impl<P: Payload> Link for UdsRawLink<P> {
    fn send(&mut self, seq: u64, peer_receive_stamp_ns: u64) -> Result<u64> {
        self.out.produce(seq);
        let stamp = monotonic_ns();
        self.out.set_stamps(stamp, peer_receive_stamp_ns);
        self.stream.write_all(bytemuck::bytes_of(&*self.out)).context("socket write")?;
        Ok(stamp)
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>> {
        set_timeout(&self.stream, &mut self.timeout, timeout)?;
        if !read_message(&mut self.stream, bytemuck::bytes_of_mut(&mut *self.inbox))? {
            return Ok(None);
        }
        let receive_ns = monotonic_ns();
        verified::<P>(&*self.inbox, receive_ns)
    }

    fn message_bytes(&self) -> usize {
        core::mem::size_of::<P::Pod>()
    }
}

// ------------------------------------------------------------------- drivers

/// How long and how many round trips one measurement may take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    pub duration: Duration,
    /// Round trips recorded at most.
    pub max_round_trips: usize,
    /// Round trips run first and not recorded (page faults, connection
    /// set-up, caches); the warm-up also ends after a fifth of `duration`.
    pub warmup_round_trips: usize,
    /// Longest wait for any one reply.
    pub reply_timeout: Duration,
}

/// Raw samples of one transport, nanoseconds. Allocated once, before
/// measuring; [`drive`] never grows them past their capacity.
#[derive(Debug, Default)]
pub struct Samples {
    pub round_trip_ns: Vec<u64>,
    /// Both directions: parent → child and child → parent.
    pub one_way_ns: Vec<u64>,
}

impl Samples {
    pub fn with_capacity(round_trips: usize) -> Self {
        Self { round_trip_ns: Vec::with_capacity(round_trips), one_way_ns: Vec::with_capacity(2 * round_trips) }
    }

    fn full(&self) -> bool {
        self.round_trip_ns.len() >= self.round_trip_ns.capacity()
            || self.one_way_ns.len() + 2 > self.one_way_ns.capacity()
    }
}

/// Sends the handshake until the child answers it (iceoryx2 connects a
/// subscriber lazily, docs/iceoryx2-notes.md §1.6); bounded by `timeout`.
pub fn connect(link: &mut dyn Link, timeout: Duration) -> Result<()> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        link.send(HANDSHAKE_SEQ, 0)?;
        if let Some(r) = link.receive(Duration::from_millis(50))?
            && r.seq == HANDSHAKE_SEQ
        {
            return Ok(());
        }
    }
    bail!("the child did not answer the handshake within {:.1} s", timeout.as_secs_f64())
}

/// Waits for the reply to `seq`, skipping stale handshake replies.
fn reply_to(link: &mut dyn Link, seq: u64, timeout: Duration) -> Result<Received> {
    let start = Instant::now();
    loop {
        let left = timeout.saturating_sub(start.elapsed());
        match link.receive(left)? {
            Some(r) if r.seq == seq => return Ok(r),
            Some(r) if r.seq == HANDSHAKE_SEQ => {}
            Some(r) => bail!("expected the reply to {seq}, got {}", r.seq),
            None => bail!("no reply to message {seq} within {:.1} s", timeout.as_secs_f64()),
        }
        if start.elapsed() >= timeout {
            bail!("no reply to message {seq} within {:.1} s", timeout.as_secs_f64());
        }
    }
}

/// The measuring side: ping, wait for the pong, record. Stops at the
/// budget's time or count, whichever comes first; then tells the child to stop.
/// Returns the number of round trips recorded.
pub fn drive(link: &mut dyn Link, budget: &Budget, samples: &mut Samples) -> Result<usize> {
    let start = Instant::now();
    let warmup_until = start + budget.duration / 5;
    let mut warming = budget.warmup_round_trips > 0;
    let mut recorded = 0;
    let mut seq = HANDSHAKE_SEQ + 1;
    while recorded < budget.max_round_trips && !samples.full() && start.elapsed() < budget.duration {
        let stamp = link.send(seq, 0)?;
        let r = reply_to(link, seq, budget.reply_timeout)?;
        if warming {
            warming = (seq as usize) < budget.warmup_round_trips && Instant::now() < warmup_until;
        } else {
            samples.round_trip_ns.push(r.receive_ns.saturating_sub(stamp));
            samples.one_way_ns.push(r.peer_receive_stamp_ns.saturating_sub(stamp));
            samples.one_way_ns.push(r.receive_ns.saturating_sub(r.send_stamp_ns));
            recorded += 1;
        }
        seq += 1;
    }
    link.send(STOP_SEQ, 0)?;
    Ok(recorded)
}

/// The echoing side: answers every message with a fresh one of the same
/// sequence number until told to stop. Bounded by `max_duration` overall and
/// `idle_timeout` between messages (the parent died). Returns the replies sent.
pub fn serve(link: &mut dyn Link, max_duration: Duration, idle_timeout: Duration) -> Result<u64> {
    let start = Instant::now();
    let mut replies = 0;
    loop {
        if start.elapsed() > max_duration {
            bail!("still running after {:.1} s: the parent never sent stop", max_duration.as_secs_f64());
        }
        match link.receive(idle_timeout)? {
            None => bail!("no message for {:.1} s: the parent is gone", idle_timeout.as_secs_f64()),
            Some(r) if r.seq == STOP_SEQ => return Ok(replies),
            Some(r) => {
                link.send(r.seq, r.receive_ns)?;
                replies += 1;
            }
        }
    }
}
