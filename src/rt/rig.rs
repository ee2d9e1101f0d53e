//! A rig over UDP (docs/rig-protocol.md): [`RigPlant`] is the controller's side, a [`Plant`] whose
//! `step` sends the actuation and waits for the rig's next sensor frame (the rig's clock paces the
//! loop); [`RigServer`] is the rig's side, serving any [`Plant`] in real time (what `mlc rig-sim`
//! runs). Both validate every datagram, count what they reject (malformed, stale epoch, duplicate,
//! out of order, lost) and never stop on a bad frame. A rig that stops answering makes `step`
//! return [`PlantFault::Timeout`] (or `Disconnected`) after its watchdog time; a controller that
//! stops answering makes the rig hold, then apply its safe command; a sensor frame that says so
//! (`RIG_SAFE`) makes `step` return `Timeout` too, with the sensors written, since what follows
//! is not the law's doing. Nothing here allocates per frame after the handshake.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::Serialize;

use crate::plant::{ActuatorKind, Plant, PlantFault};

use super::RtError;
use super::protocol::{self, Description, Header, Kind, MAX_FRAME, flags};
use super::timing::{Pacer, Pacing, now_ns};

/// Wait until `fd` is readable or `timeout_ns` passed; true when readable (or an error is pending).
fn wait_readable(fd: i32, timeout_ns: u64) -> bool {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: one valid pollfd, a valid timespec, no signal mask.
    let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    rc > 0
}

/// Controller-side settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigConfig {
    /// Watchdog: how long `step` waits for the next sensor frame before it reports a timeout.
    pub timeout: Duration,
    /// How long `connect` and `reset` wait for the rig's answer (HELLO / RESET are re-sent
    /// every 100 ms meanwhile).
    pub handshake_timeout: Duration,
}

impl Default for RigConfig {
    fn default() -> Self {
        RigConfig {
            timeout: Duration::from_millis(50),
            handshake_timeout: Duration::from_secs(2),
        }
    }
}

/// What the controller side saw on the wire.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct RigStats {
    pub sent: u64,
    pub received: u64,
    /// Steps (and resets) answered by a sensor frame.
    pub accepted: u64,
    /// Datagrams that failed to decode, or had the wrong value count.
    pub malformed: u64,
    /// Well-formed frames of a kind the controller does not expect at that point.
    pub unexpected: u64,
    /// Frames of an older epoch (before the last reset).
    pub stale: u64,
    /// Sensor frames whose sequence number is not newer than the last accepted one
    /// (duplicates and out-of-order frames).
    pub out_of_order: u64,
    /// Sequence numbers skipped (frames the rig sent that never arrived or came too late).
    pub lost: u64,
    /// Frames accepted and then superseded by a newer one already waiting (controller behind).
    pub superseded: u64,
    /// Steps that ended in the watchdog timeout (after the first, each following step of a
    /// silent rig waits only two periods and counts again).
    pub timeouts: u64,
    /// Sends or receives refused by the network (rig port closed).
    pub refused: u64,
    /// Sensor frames in which the rig reported that its own watchdog holds the safe command.
    pub rig_safe: u64,
    /// Sensor frames in which the rig reported it held the previous command (our answer late).
    pub rig_held: u64,
}

/// A rig reached over UDP, as a plant.
pub struct RigPlant {
    sock: UdpSocket,
    peer: SocketAddr,
    cfg: RigConfig,
    desc: Description,
    kind: ActuatorKind,
    epoch: u32,
    last_seq: u64,
    last_time_ns: u64,
    /// The watchdog tripped and no frame has arrived since.
    dead: bool,
    /// A sensor frame of the current epoch has been accepted.
    have_frame: bool,
    /// Flags of the last accepted sensor frame.
    last_flags: u32,
    buf: Box<[u8]>,
    out: Box<[u8]>,
    stats: RigStats,
}

impl std::fmt::Debug for RigPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigPlant")
            .field("peer", &self.peer)
            .field("desc", &self.desc)
            .field("stats", &self.stats)
            .finish()
    }
}

enum Recv {
    Frame(usize),
    Nothing,
}

impl RigPlant {
    /// Bind a socket on 127.0.0.1, say HELLO to the rig at `rig` and read its description.
    pub fn connect(rig: SocketAddr, cfg: RigConfig) -> Result<RigPlant, RtError> {
        let bind: SocketAddr = if rig.is_ipv4() {
            "127.0.0.1:0".parse().expect("literal address")
        } else {
            "[::1]:0".parse().expect("literal address")
        };
        let sock = UdpSocket::bind(bind)?;
        sock.connect(rig)?;
        sock.set_nonblocking(true)?;
        let mut p = RigPlant {
            sock,
            peer: rig,
            cfg,
            desc: Description {
                dt: 1.0,
                n_sensors: 0,
                n_actuators: 0,
                continuous: None,
                feedback: Vec::new(),
                probes: Vec::new(),
                safe: Vec::new(),
            },
            kind: ActuatorKind::OnOff,
            epoch: 0,
            last_seq: 0,
            last_time_ns: 0,
            dead: false,
            have_frame: false,
            last_flags: 0,
            buf: vec![0u8; MAX_FRAME].into_boxed_slice(),
            out: vec![0u8; MAX_FRAME].into_boxed_slice(),
            stats: RigStats::default(),
        };
        let end = now_ns() + cfg.handshake_timeout.as_nanos() as u64;
        let mut values = Vec::new();
        'outer: loop {
            p.send_frame(Kind::Hello, 0, 0, &[]);
            let resend = (now_ns() + 100_000_000).min(end);
            while let Recv::Frame(n) = p.recv_until(resend) {
                match protocol::decode(&p.buf[..n]) {
                    Ok(f) if f.header.kind == Kind::Describe => {
                        values.resize(f.n_values(), 0.0);
                        f.values_into(&mut values);
                        break 'outer;
                    }
                    Ok(_) => p.stats.unexpected += 1,
                    Err(_) => p.stats.malformed += 1,
                }
            }
            if now_ns() >= end {
                return Err(RtError::Handshake(format!(
                    "no DESCRIBE from the rig at {rig} within {:?}",
                    cfg.handshake_timeout
                )));
            }
        }
        p.desc = Description::from_values(&values).map_err(RtError::Handshake)?;
        p.kind = match p.desc.continuous {
            None => ActuatorKind::OnOff,
            Some((min, max)) => ActuatorKind::Continuous { min, max },
        };
        Ok(p)
    }

    pub fn description(&self) -> &Description {
        &self.desc
    }

    pub fn stats(&self) -> &RigStats {
        &self.stats
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// The rig's time stamp of the last accepted sensor frame (ns on the rig's clock).
    pub fn last_rig_time_ns(&self) -> u64 {
        self.last_time_ns
    }

    /// Tell the rig to stop streaming (it applies its safe command and goes idle).
    pub fn bye(&mut self) {
        self.send_frame(Kind::Bye, 0, 0, &[]);
    }

    fn send_frame(&mut self, kind: Kind, seq: u64, time_ns: u64, values: &[f64]) {
        let h = Header {
            kind,
            n_values: values.len() as u16,
            epoch: self.epoch,
            flags: 0,
            seq,
            time_ns,
        };
        let n = protocol::encode(&h, values, &mut self.out);
        match self.sock.send(&self.out[..n]) {
            Ok(_) => self.stats.sent += 1,
            Err(_) => self.stats.refused += 1,
        }
    }

    /// Receive one datagram, waiting until `end_ns` at most.
    fn recv_until(&mut self, end_ns: u64) -> Recv {
        loop {
            match self.sock.recv(&mut self.buf) {
                Ok(n) => {
                    self.stats.received += 1;
                    return Recv::Frame(n);
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    let now = now_ns();
                    if now >= end_ns {
                        return Recv::Nothing;
                    }
                    wait_readable(self.sock.as_raw_fd(), end_ns - now);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(_) => {
                    // ECONNREFUSED: the rig's port is closed; keep waiting, it may come back
                    self.stats.refused += 1;
                    let now = now_ns();
                    if now >= end_ns {
                        return Recv::Nothing;
                    }
                    wait_readable(self.sock.as_raw_fd(), (end_ns - now).min(1_000_000));
                }
            }
        }
    }

    /// Classify the datagram in `buf[..n]`: `Some(seq)` for a sensor frame newer than the last
    /// one of this epoch with the right value count.
    fn classify(&mut self, n: usize) -> Option<u64> {
        let f = match protocol::decode(&self.buf[..n]) {
            Ok(f) => f,
            Err(_) => {
                self.stats.malformed += 1;
                return None;
            }
        };
        let h = f.header;
        if h.kind != Kind::Sensors {
            self.stats.unexpected += 1;
            return None;
        }
        if h.epoch != self.epoch {
            self.stats.stale += 1;
            return None;
        }
        if f.n_values() != self.desc.n_sensors {
            self.stats.malformed += 1;
            return None;
        }
        if self.have_frame && h.seq <= self.last_seq {
            self.stats.out_of_order += 1;
            return None;
        }
        Some(h.seq)
    }

    /// Wait for the newest sensor frame with a sequence number above the last one, until `end`.
    fn await_sensors(&mut self, end_ns: u64, first: bool, sensors: &mut [f64]) -> bool {
        let mut got = false;
        // block for the first frame, then drain whatever else is already queued
        let mut until = end_ns;
        while let Recv::Frame(n) = self.recv_until(until) {
            if let Some(seq) = self.classify(n) {
                if got {
                    self.stats.superseded += 1;
                }
                self.accept(n, seq, first && !got, sensors);
                got = true;
                until = 0; // only what is already waiting
            }
        }
        if got {
            self.stats.accepted += 1;
        }
        got
    }

    /// Take the sensor frame in `buf[..n]` (already classified) as the current answer.
    fn accept(&mut self, n: usize, seq: u64, first: bool, sensors: &mut [f64]) {
        let f = match protocol::decode(&self.buf[..n]) {
            Ok(f) => f,
            Err(_) => return,
        };
        if !first && seq > self.last_seq + 1 {
            self.stats.lost += seq - self.last_seq - 1;
        }
        f.values_into(&mut sensors[..self.desc.n_sensors]);
        let (fl, t) = (f.header.flags, f.header.time_ns);
        self.last_flags = fl;
        if fl & flags::RIG_SAFE != 0 {
            self.stats.rig_safe += 1;
        }
        if fl & flags::HELD != 0 {
            self.stats.rig_held += 1;
        }
        self.last_seq = seq;
        self.have_frame = true;
        self.last_time_ns = t;
    }
}

impl Plant for RigPlant {
    fn dt(&self) -> f64 {
        self.desc.dt
    }
    fn n_actuators(&self) -> usize {
        self.desc.n_actuators
    }
    fn actuator_kind(&self) -> ActuatorKind {
        self.kind
    }
    fn safe_command(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.desc.safe);
    }
    fn n_sensors(&self) -> usize {
        self.desc.n_sensors
    }
    fn feedback_sensors(&self) -> &[usize] {
        &self.desc.feedback
    }
    fn cost_probes(&self) -> &[usize] {
        &self.desc.probes
    }

    /// Start a new epoch on the rig with `seed` (a simulated rig reseeds its noise; a real one
    /// ignores it) and wait for its first sensor frame.
    fn reset(&mut self, seed: u64, sensors: &mut [f64]) -> Result<(), PlantFault> {
        self.epoch = self.epoch.wrapping_add(1);
        self.last_seq = 0;
        self.dead = false;
        self.have_frame = false;
        let end = now_ns() + self.cfg.handshake_timeout.as_nanos() as u64;
        loop {
            self.send_frame(Kind::Reset, seed, now_ns(), &[]);
            let resend = (now_ns() + 100_000_000).min(end);
            if self.await_sensors(resend, true, sensors) {
                return Ok(());
            }
            if now_ns() >= end {
                return Err(PlantFault::Timeout);
            }
        }
    }

    fn step(&mut self, actuation: &[f64], sensors: &mut [f64]) -> Result<(), PlantFault> {
        let refused_before = self.stats.refused;
        self.send_frame(Kind::Actuation, self.last_seq, now_ns(), actuation);
        // Once the watchdog has tripped, wait only two periods per step, so the loop keeps
        // ticking (sending the safe command) at about its rate until the rig answers again.
        let wait = if self.dead {
            ((2.0 * self.desc.dt * 1e9) as u64).max(1_000_000)
        } else {
            self.cfg.timeout.as_nanos() as u64
        };
        let end = now_ns() + wait;
        if self.await_sensors(end, false, sensors) {
            self.dead = false;
            if self.last_flags & flags::RIG_SAFE != 0 {
                // the rig's watchdog gave up on our answers and holds its safe command: the
                // sensors are real, but they are not the response to the law
                return Err(PlantFault::Timeout);
            }
            Ok(())
        } else {
            self.dead = true;
            self.stats.timeouts += 1;
            if self.stats.refused > refused_before {
                Err(PlantFault::Disconnected)
            } else {
                Err(PlantFault::Timeout)
            }
        }
    }
}

/// Rig-side settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigServerConfig {
    /// Periods without a new actuation frame after which the rig applies its safe command.
    pub watchdog_periods: u32,
    /// Without any valid frame from the controller for this long, stop streaming and go idle.
    pub idle_after: Duration,
    /// Spin before each deadline (ns) of the rig's wall-clock pacing.
    pub spin_ns: u64,
    /// Step as soon as the controller has answered the newest sensor frame instead of waiting
    /// for the period's deadline; without an answer the rig still waits the full period (so the
    /// hold and watchdog rules are unchanged). For simulated rigs in tests: a campaign then runs
    /// as fast as the round trips allow. A real rig keeps its clock (`false`).
    pub lockstep: bool,
}

impl Default for RigServerConfig {
    fn default() -> Self {
        RigServerConfig {
            watchdog_periods: 20,
            idle_after: Duration::from_secs(2),
            spin_ns: 300_000,
            lockstep: false,
        }
    }
}

/// What the rig side saw on the wire.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct RigServerStats {
    pub received: u64,
    pub malformed: u64,
    /// Frames from an address other than the controller of the current epoch.
    pub foreign: u64,
    pub stale: u64,
    /// Actuation frames answering a sensor frame not sent yet.
    pub future: u64,
    /// Actuation frames not newer than one already taken (duplicates, out of order).
    pub out_of_order: u64,
    /// Actuation frames with non-finite values (the safe value is used for those actuators).
    pub bad_values: u64,
    pub accepted: u64,
    /// Accepted frames that answered the latest sensor frame / an older one.
    pub on_time: u64,
    pub late: u64,
    /// Periods stepped without a new command (previous command held).
    pub held: u64,
    /// Times the rig's watchdog switched to the safe command, and periods spent in it.
    pub watchdog_trips: u64,
    pub safe_periods: u64,
    pub steps: u64,
    pub sent: u64,
    pub send_errors: u64,
    pub resets: u64,
    pub hellos: u64,
    pub plant_faults: u64,
    /// Periods the rig started a full period late (its own pacing overruns).
    pub overruns: u64,
}

/// Serves a plant over the rig protocol in real time.
pub struct RigServer {
    sock: UdpSocket,
    plant: Box<dyn Plant>,
    cfg: RigServerConfig,
    desc_values: Vec<f64>,
    safe: Vec<f64>,
    cmd: Vec<f64>,
    next_cmd: Vec<f64>,
    sensors: Vec<f64>,
    buf: Box<[u8]>,
    out: Box<[u8]>,
    stats: RigServerStats,
    // session state
    peer: Option<SocketAddr>,
    epoch: u32,
    running: bool,
    seq: u64,
    newest_act: Option<u64>,
    fresh: bool,
    misses: u32,
    in_safe: bool,
    last_heard_ns: u64,
    /// Start of the current period (lockstep pacing).
    period_start_ns: u64,
}

impl RigServer {
    /// Bind `listen` (use 127.0.0.1) for `plant`.
    pub fn bind(
        listen: SocketAddr,
        plant: Box<dyn Plant>,
        cfg: RigServerConfig,
    ) -> Result<RigServer, RtError> {
        let sock = UdpSocket::bind(listen)?;
        sock.set_nonblocking(true)?;
        let kind = plant.actuator_kind();
        let mut safe = vec![0.0; plant.n_actuators()];
        plant.safe_command(&mut safe);
        let desc = Description {
            dt: plant.dt(),
            n_sensors: plant.n_sensors(),
            n_actuators: plant.n_actuators(),
            continuous: match kind {
                ActuatorKind::OnOff => None,
                ActuatorKind::Continuous { min, max } => Some((min, max)),
            },
            feedback: plant.feedback_sensors().to_vec(),
            probes: plant.cost_probes().to_vec(),
            safe: safe.clone(),
        };
        let desc_values = desc.to_values();
        if desc_values.len() > protocol::MAX_VALUES || desc.n_sensors > protocol::MAX_VALUES {
            return Err(RtError::config(
                "plant",
                desc.n_sensors,
                "a plant small enough for one frame",
            ));
        }
        Ok(RigServer {
            sock,
            cmd: safe.clone(),
            next_cmd: safe.clone(),
            sensors: vec![0.0; plant.n_sensors()],
            plant,
            cfg,
            desc_values,
            safe,
            buf: vec![0u8; MAX_FRAME].into_boxed_slice(),
            out: vec![0u8; MAX_FRAME].into_boxed_slice(),
            stats: RigServerStats::default(),
            peer: None,
            epoch: 0,
            running: false,
            seq: 0,
            newest_act: None,
            fresh: false,
            misses: 0,
            in_safe: false,
            last_heard_ns: 0,
            period_start_ns: 0,
        })
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    pub fn stats(&self) -> &RigServerStats {
        &self.stats
    }

    pub fn plant(&self) -> &dyn Plant {
        self.plant.as_ref()
    }

    fn send_to(&mut self, kind: Kind, flags: u32, peer: SocketAddr, which: Payload) {
        let h = Header {
            kind,
            n_values: 0,
            epoch: self.epoch,
            flags,
            seq: self.seq,
            time_ns: now_ns(),
        };
        let values: &[f64] = match which {
            Payload::Description => &self.desc_values,
            Payload::Sensors => &self.sensors,
        };
        let n = protocol::encode(&h, values, &mut self.out);
        match self.sock.send_to(&self.out[..n], peer) {
            Ok(_) => self.stats.sent += 1,
            Err(_) => self.stats.send_errors += 1,
        }
    }

    fn handle(&mut self, n: usize, from: SocketAddr) {
        self.stats.received += 1;
        let f = match protocol::decode(&self.buf[..n]) {
            Ok(f) => f,
            Err(_) => {
                self.stats.malformed += 1;
                return;
            }
        };
        let h = f.header;
        match h.kind {
            Kind::Hello => {
                self.stats.hellos += 1;
                self.send_to(Kind::Describe, 0, from, Payload::Description);
            }
            Kind::Reset => {
                if self.running && self.peer == Some(from) && h.epoch == self.epoch {
                    return; // a repeated RESET of the current epoch: already done
                }
                self.stats.resets += 1;
                self.peer = Some(from);
                self.epoch = h.epoch;
                self.seq = 0;
                self.newest_act = None;
                self.fresh = false;
                self.misses = 0;
                self.in_safe = false;
                self.cmd.copy_from_slice(&self.safe);
                if self.plant.reset(h.seq, &mut self.sensors).is_err() {
                    self.stats.plant_faults += 1;
                }
                self.running = true;
                self.last_heard_ns = now_ns();
                self.period_start_ns = self.last_heard_ns;
                self.send_to(Kind::Sensors, 0, from, Payload::Sensors);
            }
            Kind::Actuation => {
                if self.peer != Some(from) {
                    self.stats.foreign += 1;
                } else if h.epoch != self.epoch || !self.running {
                    self.stats.stale += 1;
                } else if f.n_values() != self.cmd.len() {
                    self.stats.malformed += 1;
                } else if h.seq > self.seq {
                    self.stats.future += 1;
                } else if self.newest_act.is_some_and(|s| h.seq <= s) {
                    self.stats.out_of_order += 1;
                } else {
                    let mut bad = false;
                    for (j, c) in self.next_cmd.iter_mut().enumerate() {
                        let v = f.value(j);
                        if v.is_finite() {
                            *c = v;
                        } else {
                            *c = self.safe[j];
                            bad = true;
                        }
                    }
                    if bad {
                        self.stats.bad_values += 1;
                    }
                    self.newest_act = Some(h.seq);
                    self.fresh = true;
                    self.stats.accepted += 1;
                    if h.seq == self.seq {
                        self.stats.on_time += 1;
                    } else {
                        self.stats.late += 1;
                    }
                    self.last_heard_ns = now_ns();
                }
            }
            Kind::Bye => {
                if self.peer == Some(from) && h.epoch == self.epoch {
                    self.running = false;
                    self.cmd.copy_from_slice(&self.safe);
                }
            }
            Kind::Describe | Kind::Sensors => self.stats.malformed += 1,
        }
    }

    fn drain(&mut self) {
        loop {
            match self.sock.recv_from(&mut self.buf) {
                Ok((n, from)) => self.handle(n, from),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                // WouldBlock: nothing more waiting; other errors are ICMP echoes of a gone peer
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return,
                Err(_) => self.stats.send_errors += 1,
            }
        }
    }

    /// One period of a running session: pick the command, step, send the sensors.
    fn period(&mut self) {
        let mut fl = 0;
        if self.fresh {
            self.cmd.copy_from_slice(&self.next_cmd);
            self.fresh = false;
            self.misses = 0;
            self.in_safe = false;
        } else {
            self.stats.held += 1;
            fl |= flags::HELD;
            self.misses = self.misses.saturating_add(1);
            if self.misses >= self.cfg.watchdog_periods {
                if !self.in_safe {
                    self.stats.watchdog_trips += 1;
                    self.in_safe = true;
                }
                self.cmd.copy_from_slice(&self.safe);
            }
        }
        if self.in_safe {
            fl |= flags::RIG_SAFE;
            self.stats.safe_periods += 1;
        }
        if self.plant.step(&self.cmd, &mut self.sensors).is_err() {
            self.stats.plant_faults += 1;
        }
        self.stats.steps += 1;
        self.seq += 1;
        if let Some(peer) = self.peer {
            self.send_to(Kind::Sensors, fl, peer, Payload::Sensors);
        }
    }

    /// Lockstep pacing: return once the controller answered the newest sensor frame, or when a
    /// period has passed since the last step (or the session started).
    fn await_answer(&mut self, period_ns: u64) {
        let deadline = self.period_start_ns.saturating_add(period_ns);
        loop {
            self.drain();
            if !self.running || (self.fresh && self.newest_act == Some(self.seq)) {
                break;
            }
            let now = now_ns();
            if now >= deadline {
                break;
            }
            wait_readable(self.sock.as_raw_fd(), deadline - now);
        }
        self.period_start_ns = now_ns();
    }

    /// Serve until `stop` is set: idle until a controller sends RESET, then step the plant once
    /// per period of wall-clock time and stream its sensors.
    pub fn serve(&mut self, stop: &AtomicBool) -> RigServerStats {
        let period_ns = (self.plant.dt() * 1e9).round() as u64;
        let idle_ns = self.cfg.idle_after.as_nanos() as u64;
        let mut pacer = Pacer::new(Pacing::WallClock {
            period_ns,
            spin_ns: self.cfg.spin_ns,
        });
        let mut overruns_base = 0;
        while !stop.load(Ordering::Relaxed) {
            if !self.running {
                wait_readable(self.sock.as_raw_fd(), 50_000_000);
                self.drain();
                if self.running {
                    // a fresh schedule for the new session
                    overruns_base += pacer.overruns();
                    pacer = Pacer::new(pacer.pacing());
                    pacer.wait();
                }
                continue;
            }
            if self.cfg.lockstep {
                self.await_answer(period_ns);
            } else {
                pacer.wait();
            }
            self.drain();
            if !self.running {
                continue;
            }
            if now_ns().saturating_sub(self.last_heard_ns) > idle_ns {
                self.running = false;
                self.cmd.copy_from_slice(&self.safe);
                continue;
            }
            self.period();
        }
        self.stats.overruns = overruns_base + pacer.overruns();
        self.stats
    }
}

enum Payload {
    Description,
    Sensors,
}
