//! The rig over UDP on loopback: a real-time rig server and the loop end to end (frames counted
//! on both sides), scripted peers that send malformed, stale, duplicated and out-of-order frames
//! (each rejected and counted), and a rig that dies mid-run (safe command, a clear status, the
//! loop keeps ticking). No timing assertions: counts and states only.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use mlc::gp::{Expr, Interpreter};
use mlc::plant::{ActuatorKind, Plant, PlantFault};
use mlc::rt::oscillator::Oscillator;
use mlc::rt::protocol::{self, Description, Header, Kind, MAX_FRAME, flags};
use mlc::rt::rig::RigServerConfig;
use mlc::rt::{EpisodeConfig, RigConfig, RigPlant, RigServer, RigServerStats, run_episode};

fn localhost() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

/// A rig that spins little (the machine is shared) and, unless a test is about the watchdog,
/// tolerates half a second of controller silence: host stalls of tens of ms happen on this VM
/// and are not what these tests check.
fn server_cfg(watchdog_periods: u32) -> RigServerConfig {
    RigServerConfig {
        spin_ns: 50_000,
        watchdog_periods,
        ..Default::default()
    }
}

fn start_server(
    kind: ActuatorKind,
    watchdog_periods: u32,
) -> (SocketAddr, Arc<AtomicBool>, JoinHandle<RigServerStats>) {
    let mut server = RigServer::bind(
        localhost(),
        Box::new(Oscillator::new(kind)),
        server_cfg(watchdog_periods),
    )
    .unwrap();
    let addr = server.local_addr().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let h = std::thread::spawn(move || server.serve(&stop2));
    (addr, stop, h)
}

fn law(text: &str, plant: &RigPlant, cfg: &EpisodeConfig) -> Interpreter {
    let layout = cfg
        .inputs
        .layout(plant.feedback_sensors().len(), plant.n_actuators());
    Interpreter::new(&Expr::parse(text).unwrap(), &layout).unwrap()
}

fn rig_cfg() -> RigConfig {
    RigConfig {
        // generous: other builds load this machine, and a stall is not what this test checks
        timeout: Duration::from_millis(500),
        ..Default::default()
    }
}

#[test]
fn loop_runs_against_a_real_time_rig_and_both_sides_count_the_frames() {
    let (addr, stop, server) = start_server(ActuatorKind::OnOff, 500);
    let mut rig = RigPlant::connect(addr, rig_cfg()).unwrap();
    assert_eq!(rig.n_sensors(), 5);
    assert_eq!(rig.feedback_sensors(), &[0, 2, 4]);
    assert_eq!(rig.actuator_kind(), ActuatorKind::OnOff);
    let cfg = EpisodeConfig {
        settle: 0.5,
        duration: 1.5,
        ..Default::default()
    };
    let l = law("(- S0 (* 0.5 S2))", &rig, &cfg);
    let ep = run_episode(&l, &mut rig, &cfg, 11).unwrap();
    rig.bye();
    // an intruder's junk and a foreign actuation frame reach the rig too
    let intruder = UdpSocket::bind(localhost()).unwrap();
    intruder.send_to(b"not a frame", addr).unwrap();
    let mut buf = [0u8; MAX_FRAME];
    let h = Header {
        kind: Kind::Actuation,
        n_values: 1,
        epoch: 1,
        flags: 0,
        seq: 1,
        time_ns: 0,
    };
    let n = protocol::encode(&h, &[1.0], &mut buf);
    intruder.send_to(&buf[..n], addr).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    let s = server.join().unwrap();
    let c = *rig.stats();

    assert!(ep.valid, "{}", ep.status);
    assert_eq!(ep.ticks, 2000);
    assert_eq!(ep.counters.faults(), 0);
    assert!(ep.costs.as_ref().unwrap().k > 0.0);
    let duty = ep.duty_cycle[0];
    assert!(
        duty > 0.0 && duty < 1.0,
        "feedback law should switch: duty {duty}"
    );
    // controller side: one accepted frame after the reset plus one per step
    assert_eq!(c.accepted, ep.ticks + 1);
    assert_eq!(
        c.malformed + c.stale + c.out_of_order + c.timeouts,
        0,
        "{c:?}"
    );
    // everything the controller sent arrived (loopback); everything it got, the rig sent
    assert_eq!(s.received, c.sent + 2, "{s:?} vs {c:?}");
    assert!(s.sent >= c.received);
    // one actuation frame per step was accepted by the rig
    assert_eq!(s.accepted, ep.ticks);
    assert_eq!(s.on_time + s.late, s.accepted);
    assert_eq!(s.resets, 1);
    assert_eq!((s.malformed, s.foreign), (1, 1), "{s:?}");
    assert_eq!(s.steps, s.sent - 1 - s.hellos); // one sensor frame per step + the reset's
}

/// A scripted controller: talks to the rig server frame by frame.
struct FakeController {
    sock: UdpSocket,
    buf: [u8; MAX_FRAME],
}

impl FakeController {
    fn new(rig: SocketAddr) -> Self {
        let sock = UdpSocket::bind(localhost()).unwrap();
        sock.connect(rig).unwrap();
        sock.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        FakeController {
            sock,
            buf: [0u8; MAX_FRAME],
        }
    }
    fn send(&mut self, kind: Kind, epoch: u32, seq: u64, values: &[f64]) {
        let h = Header {
            kind,
            n_values: values.len() as u16,
            epoch,
            flags: 0,
            seq,
            time_ns: 0,
        };
        let mut out = [0u8; MAX_FRAME];
        let n = protocol::encode(&h, values, &mut out);
        self.sock.send(&out[..n]).unwrap();
    }
    fn recv(&mut self) -> (Header, Vec<f64>) {
        let n = self.sock.recv(&mut self.buf).unwrap();
        let f = protocol::decode(&self.buf[..n]).unwrap();
        let mut v = vec![0.0; f.n_values()];
        f.values_into(&mut v);
        (f.header, v)
    }
}

#[test]
fn rig_rejects_malformed_stale_duplicate_out_of_order_and_future_frames() {
    let (addr, stop, server) = start_server(
        ActuatorKind::Continuous {
            min: -1.0,
            max: 1.0,
        },
        20,
    );
    let mut c = FakeController::new(addr);
    c.send(Kind::Hello, 0, 0, &[]);
    let (h, v) = c.recv();
    assert_eq!(h.kind, Kind::Describe);
    let d = Description::from_values(&v).unwrap();
    assert_eq!(
        (d.n_sensors, d.n_actuators, d.continuous),
        (5, 1, Some((-1.0, 1.0)))
    );
    c.send(Kind::Reset, 1, 42, &[]);
    let (h, _) = c.recv();
    assert_eq!((h.kind, h.epoch, h.seq), (Kind::Sensors, 1, 0));
    // wait for sensor frame 3, answer it, then misbehave
    let mut last = h;
    while last.seq < 3 {
        last = c.recv().0;
    }
    c.send(Kind::Actuation, 1, last.seq, &[0.5]); // accepted
    c.send(Kind::Actuation, 1, last.seq, &[0.5]); // duplicate
    c.send(Kind::Actuation, 1, last.seq - 1, &[0.5]); // out of order
    c.send(Kind::Actuation, 1, last.seq + 1000, &[0.5]); // answers a frame never sent
    c.send(Kind::Actuation, 0, last.seq, &[0.5]); // stale epoch
    c.send(Kind::Actuation, 1, last.seq, &[0.5, 0.5]); // wrong value count
    c.sock.send(&[0u8; 40]).unwrap(); // bad magic
    c.send(Kind::Reset, 1, 42, &[]); // a repeated reset of the same epoch is a no-op
    // then go silent: the rig holds, then its watchdog applies the safe command
    let mut saw_safe = false;
    for _ in 0..200 {
        let (h, _) = c.recv();
        if h.flags & flags::RIG_SAFE != 0 {
            saw_safe = true;
            break;
        }
    }
    assert!(
        saw_safe,
        "the rig's watchdog never reported the safe command"
    );
    c.send(Kind::Bye, 1, 0, &[]);
    std::thread::sleep(Duration::from_millis(50));
    stop.store(true, Ordering::Relaxed);
    let s = server.join().unwrap();
    assert_eq!(s.accepted, 1, "{s:?}");
    assert_eq!(s.out_of_order, 2, "{s:?}");
    assert_eq!(s.future, 1, "{s:?}");
    assert_eq!(s.stale, 1, "{s:?}");
    assert_eq!(s.malformed, 2, "{s:?}");
    assert_eq!(s.resets, 1, "{s:?}");
    assert_eq!(s.watchdog_trips, 1, "{s:?}");
    assert!(s.safe_periods >= 1 && s.held >= s.safe_periods);
}

/// A scripted rig for the controller side.
#[test]
fn controller_rejects_malformed_stale_duplicate_and_out_of_order_frames_and_times_out() {
    let rig_sock = UdpSocket::bind(localhost()).unwrap();
    rig_sock
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let addr = rig_sock.local_addr().unwrap();
    let script = std::thread::spawn(move || {
        let mut buf = [0u8; MAX_FRAME];
        let mut out = [0u8; MAX_FRAME];
        let recv = |buf: &mut [u8]| {
            let (n, from) = rig_sock.recv_from(buf).unwrap();
            let h = protocol::decode(&buf[..n]).unwrap().header;
            (h, from)
        };
        let send = |out: &mut [u8], to, kind, epoch, seq, values: &[f64]| {
            let h = Header {
                kind,
                n_values: values.len() as u16,
                epoch,
                flags: 0,
                seq,
                time_ns: seq * 1000,
            };
            let n = protocol::encode(&h, values, out);
            rig_sock.send_to(&out[..n], to).unwrap();
        };
        let (h, from) = recv(&mut buf);
        assert_eq!(h.kind, Kind::Hello);
        let desc = Description {
            dt: 1e-3,
            n_sensors: 2,
            n_actuators: 1,
            continuous: None,
            feedback: vec![1],
            probes: vec![0, 1],
            safe: vec![0.0],
        };
        send(&mut out, from, Kind::Describe, 0, 0, &desc.to_values());
        let (h, _) = recv(&mut buf);
        assert_eq!(h.kind, Kind::Reset);
        let e = h.epoch;
        send(&mut out, from, Kind::Sensors, e, 0, &[1.0, 2.0]);
        // step 1
        let (h, _) = recv(&mut buf);
        assert_eq!((h.kind, h.seq), (Kind::Actuation, 0));
        rig_sock.send_to(b"garbage", from).unwrap(); // malformed
        send(&mut out, from, Kind::Sensors, e, 1, &[1.0]); // wrong count: malformed
        send(
            &mut out,
            from,
            Kind::Sensors,
            e.wrapping_sub(1),
            1,
            &[9.0, 9.0],
        ); // stale
        send(&mut out, from, Kind::Sensors, e, 0, &[9.0, 9.0]); // duplicate of 0
        send(&mut out, from, Kind::Describe, e, 1, &[]); // unexpected kind
        send(&mut out, from, Kind::Sensors, e, 3, &[3.0, 4.0]); // accepted, 2 lost
        // step 2: an out-of-order frame, then silence -> timeout
        let (h, _) = recv(&mut buf);
        assert_eq!((h.kind, h.seq), (Kind::Actuation, 3));
        send(&mut out, from, Kind::Sensors, e, 2, &[9.0, 9.0]);
        // step 3 (the controller is now in fast-fail mode): answer again
        let (h, _) = recv(&mut buf);
        assert_eq!(h.kind, Kind::Actuation);
        send(&mut out, from, Kind::Sensors, e, 4, &[5.0, 6.0]);
        send(&mut out, from, Kind::Sensors, e, 5, &[7.0, 8.0]); // newer one already waiting
    });
    let mut rig = RigPlant::connect(
        addr,
        RigConfig {
            timeout: Duration::from_millis(200),
            ..Default::default()
        },
    )
    .unwrap();
    let mut s = [0.0; 2];
    rig.reset(1, &mut s).unwrap();
    assert_eq!(s, [1.0, 2.0]);
    rig.step(&[1.0], &mut s).unwrap();
    assert_eq!(s, [3.0, 4.0]);
    assert_eq!(rig.step(&[1.0], &mut s), Err(PlantFault::Timeout));
    assert_eq!(s, [3.0, 4.0], "sensors untouched by a rejected frame");
    // the answer to step 3 may race the short fast-fail wait; retry a few steps
    let mut ok = false;
    for _ in 0..50 {
        if rig.step(&[0.0], &mut s).is_ok() {
            ok = true;
            break;
        }
    }
    assert!(ok, "the controller did not recover once the rig answered");
    script.join().unwrap();
    // the newest of two waiting frames wins (or the second is taken by the next step)
    let st = *rig.stats();
    assert_eq!(st.malformed, 2, "{st:?}");
    assert_eq!(st.stale, 1, "{st:?}");
    assert_eq!(st.out_of_order, 2, "{st:?}");
    assert_eq!(st.unexpected, 1, "{st:?}");
    assert_eq!(st.lost, 2, "{st:?}");
    assert!(st.timeouts >= 1);
    assert!(s == [7.0, 8.0] || s == [5.0, 6.0]);
}

#[test]
fn killed_rig_means_safe_command_counted_faults_and_an_invalid_evaluation() {
    let (addr, stop, server) = start_server(ActuatorKind::OnOff, 500);
    let mut rig = RigPlant::connect(
        addr,
        RigConfig {
            timeout: Duration::from_millis(100),
            ..Default::default()
        },
    )
    .unwrap();
    let cfg = EpisodeConfig {
        settle: 0.2,
        duration: 0.8,
        traces: true,
        ..Default::default()
    };
    // a law that keeps the jets on, so the safe command (off) is visible in the trace
    let l = law("(+ 1.0 (* 0.0 S0))", &rig, &cfg);
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        stop.store(true, Ordering::Relaxed);
        // joining drops the server and closes its socket: the port is gone
        server.join().unwrap()
    });
    let ep = run_episode(&l, &mut rig, &cfg, 5).unwrap();
    let s = killer.join().unwrap();
    assert_eq!(ep.ticks, 1000, "the loop kept running to the end");
    assert!(!ep.valid);
    assert!(
        ep.status.to_string().contains("plant fault"),
        "{}",
        ep.status
    );
    let faults = ep.counters.timeouts + ep.counters.disconnects;
    assert!(faults > 0, "{:?}", ep.counters);
    assert!(ep.counters.safe_ticks > 0);
    let cmds = &ep.traces.as_ref().unwrap().commands;
    assert!(
        cmds.contains(&1.0) && cmds.last() == Some(&0.0),
        "jets on, then safe (off)"
    );
    assert!(s.steps > 0 && s.steps < 1000);
}

#[test]
fn hot_swaps_on_a_live_rig() {
    use mlc::law::Law;
    use mlc::rt::{LiveConfig, LiveLoop, Pacing};
    let (addr, stop, server) = start_server(ActuatorKind::OnOff, 500);
    let rig = RigPlant::connect(addr, rig_cfg()).unwrap();
    let cfg = EpisodeConfig::default();
    let layout = cfg.inputs.layout(3, 1);
    let make = |t: &str| -> Box<dyn Law> {
        Box::new(Interpreter::new(&Expr::parse(t).unwrap(), &layout).unwrap())
    };
    let live_cfg = LiveConfig {
        pacing: Pacing::ByPlant {
            period_ns: 1_000_000,
        },
        settle: 0.01,
        duration: 0.02,
        ..Default::default()
    };
    let mut live = LiveLoop::start(rig, make("(- S0 S2)"), live_cfg).unwrap();
    let mut back = 0;
    for k in 0..20 {
        // each law runs ~40 rig periods before the next comes
        let t = live.ticks();
        while live.ticks() < t + 40 {
            std::thread::sleep(Duration::from_millis(2));
        }
        let law = make(if k % 2 == 0 { "(* -1 S1)" } else { "(- S0 S2)" });
        live.swap(law).unwrap();
        while let Some(r) = live.try_retired() {
            assert_eq!(r.segment.faults, 0, "{:?}", r.segment);
            assert!(
                r.segment.k.is_some(),
                "scored after settle + T: {:?}",
                r.segment
            );
            back += 1;
        }
    }
    let report = live.stop();
    stop.store(true, Ordering::Relaxed);
    let s = server.join().unwrap();
    assert_eq!(report.swaps, 20);
    assert_eq!(back + report.laws.len(), 21);
    assert_eq!(report.counters.faults(), 0);
    // the loop ticked once per rig frame it took
    assert!(s.accepted >= report.ticks - 1 && s.accepted <= report.ticks);
}

#[test]
fn a_rig_in_its_safe_state_fails_the_step_but_delivers_the_sensors() {
    let rig_sock = UdpSocket::bind(localhost()).unwrap();
    rig_sock
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let addr = rig_sock.local_addr().unwrap();
    let script = std::thread::spawn(move || {
        let mut buf = [0u8; MAX_FRAME];
        let mut out = [0u8; MAX_FRAME];
        let mut send = |to, kind, epoch, seq, fl, values: &[f64]| {
            let h = Header {
                kind,
                n_values: values.len() as u16,
                epoch,
                flags: fl,
                seq,
                time_ns: 0,
            };
            let n = protocol::encode(&h, values, &mut out);
            rig_sock.send_to(&out[..n], to).unwrap();
        };
        let mut epoch = 0;
        for step in 0..4 {
            let (n, from) = rig_sock.recv_from(&mut buf).unwrap();
            let h = protocol::decode(&buf[..n]).unwrap().header;
            match (step, h.kind) {
                (0, Kind::Hello) => {
                    let d = Description {
                        dt: 1e-3,
                        n_sensors: 1,
                        n_actuators: 1,
                        continuous: None,
                        feedback: vec![0],
                        probes: vec![0],
                        safe: vec![0.0],
                    };
                    send(from, Kind::Describe, 0, 0, 0, &d.to_values());
                }
                (1, Kind::Reset) => {
                    epoch = h.epoch;
                    send(from, Kind::Sensors, epoch, 0, 0, &[1.0]);
                }
                (2, Kind::Actuation) => {
                    send(from, Kind::Sensors, epoch, 1, flags::RIG_SAFE, &[2.0])
                }
                (3, Kind::Actuation) => send(from, Kind::Sensors, epoch, 2, 0, &[3.0]),
                other => panic!("unexpected {other:?}"),
            }
        }
    });
    let mut rig = RigPlant::connect(addr, rig_cfg()).unwrap();
    let mut s = [0.0];
    rig.reset(0, &mut s).unwrap();
    assert_eq!(rig.step(&[1.0], &mut s), Err(PlantFault::Timeout));
    assert_eq!(s, [2.0]);
    assert_eq!(rig.step(&[0.0], &mut s), Ok(()));
    assert_eq!(s, [3.0]);
    script.join().unwrap();
    assert_eq!(rig.stats().rig_safe, 1);
}
