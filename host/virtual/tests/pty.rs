//! The PTY server seen from a host that opens the slave like a serial port.

mod common;

use std::time::{Duration, Instant};

use common::{temp_link, tick_of, Host};
use sledge_protocol::{Command, DeviceKind, DeviceMessage, HostMessage};
use sledge_virtual::{spawn_pty, SimConfig, Speed, VirtualConfig};

const T: Duration = Duration::from_secs(5);

fn get_info(host: &mut Host) -> Vec<DeviceMessage> {
    let seq = host.send(&HostMessage::Command(Command::GetInfo));
    let mut acked = false;
    let got = host
        .recv_until(T, |m| {
            if matches!(m, DeviceMessage::Ack(a) if a.seq == seq) {
                acked = true;
            }
            acked && matches!(m, DeviceMessage::Hello(_))
        })
        .unwrap_or_else(|e| panic!("no Ack + Hello: {e}"));
    assert!(acked);
    got
}

#[test]
fn get_info_is_answered_with_ack_and_hello() {
    let dev = spawn_pty(VirtualConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    let mut host = Host::open(&dev.path()).unwrap_or_else(|e| panic!("{e}"));
    let got = get_info(&mut host);
    let Some(DeviceMessage::Hello(h)) = got.last() else {
        panic!("{got:?}")
    };
    assert_eq!(h.device_kind, DeviceKind::Virtual);
    assert_eq!(h.device_id, SimConfig::default().device_id);
    assert_eq!(host.errors, 0);
    // Telemetry flows in real time: ~250 frames per second.
    let start = Instant::now();
    let mut first = None;
    let mut last = 0;
    let _ = host.recv_until(Duration::from_millis(500), |m| {
        if let Some(t) = tick_of(m) {
            first.get_or_insert(t);
            last = t;
        }
        false
    });
    let ticks = last - first.unwrap_or(last);
    let wall = start.elapsed().as_secs_f64();
    assert!(
        ticks > 50 && f64::from(ticks) < 250.0 * wall * 1.5 + 10.0,
        "{ticks} in {wall}"
    );
    dev.stop().unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn a_host_can_close_and_reopen_the_port() {
    let dev = spawn_pty(VirtualConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    for _ in 0..3 {
        let mut host = Host::open(&dev.path()).unwrap_or_else(|e| panic!("{e}"));
        get_info(&mut host);
        drop(host);
        std::thread::sleep(Duration::from_millis(60));
    }
    assert_eq!(dev.generation(), 1);
}

#[test]
fn unplug_closes_the_port_and_replug_keeps_the_device_running() {
    let link = temp_link("unplug");
    let dev = spawn_pty(VirtualConfig {
        link: Some(link.clone()),
        ..VirtualConfig::default()
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(std::fs::read_link(&link).ok(), Some(dev.path()));
    let mut host = Host::open(&link).unwrap_or_else(|e| panic!("{e}"));
    get_info(&mut host);
    let mut before = 0;
    host.recv_until(T, |m| {
        before = tick_of(m).unwrap_or(0);
        before > 0
    })
    .unwrap_or_else(|e| panic!("{e}"));

    dev.unplug(Duration::from_millis(400));
    assert!(
        host.wait_hangup(Duration::from_secs(2)),
        "host did not see the unplug"
    );
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "link still there while unplugged"
    );
    drop(host);

    let deadline = Instant::now() + T;
    while dev.generation() < 2 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(dev.generation(), 2);
    assert_eq!(std::fs::read_link(&link).ok(), Some(dev.path()));

    let mut host = Host::open(&link).unwrap_or_else(|e| panic!("{e}"));
    let got = host
        .recv_until(T, |m| tick_of(m).is_some())
        .unwrap_or_else(|e| panic!("{e}"));
    let after = got.iter().find_map(tick_of).unwrap_or(0);
    // Not reset (no boot Hello, ticks go on) and it ran while unplugged.
    assert!(
        !got.iter().any(|m| matches!(m, DeviceMessage::Hello(_))),
        "{got:?}"
    );
    assert!(after >= before + 90, "{before} -> {after}");
    get_info(&mut host);
    drop(dev);
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "link left behind"
    );
}

#[test]
fn garbage_hook_corrupts_the_stream_then_frames_resume() {
    let dev = spawn_pty(VirtualConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    let mut host = Host::open(&dev.path()).unwrap_or_else(|e| panic!("{e}"));
    get_info(&mut host);
    assert_eq!(host.errors, 0);
    dev.garbage(64);
    let mut n = 0;
    host.recv_until(T, |m| {
        n += u32::from(tick_of(m).is_some());
        n > 20
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(host.errors >= 1);
}

#[test]
fn reset_hook_reboots_the_device() {
    let dev = spawn_pty(VirtualConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    let mut host = Host::open(&dev.path()).unwrap_or_else(|e| panic!("{e}"));
    let mut before = 0;
    host.recv_until(T, |m| {
        before = tick_of(m).unwrap_or(0);
        before > 50
    })
    .unwrap_or_else(|e| panic!("{e}"));
    dev.reset();
    let got = host
        .recv_until(T, |m| matches!(m, DeviceMessage::Hello(_)))
        .unwrap_or_else(|e| panic!("no boot Hello: {e}"));
    assert!(!got.is_empty());
    let got = host
        .recv_until(T, |m| tick_of(m).is_some())
        .unwrap_or_else(|e| panic!("{e}"));
    let after = got.iter().find_map(tick_of).unwrap_or(u32::MAX);
    assert!(after < before, "{before} -> {after}");
}

#[test]
fn max_speed_is_paced_by_the_baud_rate_in_simulated_time() {
    let baud = 9_600;
    let dev = spawn_pty(VirtualConfig {
        sim: SimConfig {
            baud: Some(baud),
            ..SimConfig::default()
        },
        speed: Speed::Max,
        link: None,
        lockstep: false,
    })
    .unwrap_or_else(|e| panic!("{e}"));
    let mut host = Host::open(&dev.path()).unwrap_or_else(|e| panic!("{e}"));
    // `Max` mode is paced by the host's frames: ping per 25 ticks read, as
    // `sledge-bench` does, until well past real time.
    host.recv_pinging(T * 6, 25, |m| tick_of(m).is_some_and(|t| t > 1_600))
        .unwrap_or_else(|e| panic!("{e}"));
    // Bytes first: simulated time only grows after.
    let written = dev.bytes_written() as f64;
    let sim_s = dev.sim_time_us() as f64 * 1e-6;
    let line = f64::from(baud) / 10.0 * sim_s;
    // Past 6.4 s of device time (not timed: a host that keeps up sets the pace) ...
    assert!(sim_s > 6.4, "{sim_s} s simulated");
    // ... and exactly the line rate per simulated second: what the host read
    // plus what is still queued in the server and the PTY.
    assert!(written <= line + 1.0, "{written} > {line}");
    assert!(written >= line - 16_384.0, "{written} < {line}");
    // (The counter moves after the write returns: look again a bit later.)
    std::thread::sleep(Duration::from_millis(50));
    assert!(host.bytes as u64 <= dev.bytes_written());
    assert_eq!(dev.bytes_dropped(), 0);
}

/// Lock step (`sledge_virtual::lockstep`) seen from the wire: no tick before
/// the first Ping, the clock stops at nonce + lead, and a command behind a
/// Ping lands after exactly that tick, however long the host took to send it.
#[test]
fn lock_step_holds_at_the_lead_and_applies_a_command_at_its_anchor() {
    use sledge_protocol::EventKind;
    use sledge_virtual::LOCKSTEP_LEAD_TICKS as LEAD;
    for speed in [Speed::Max, Speed::Factor(50.0)] {
        let dev = spawn_pty(VirtualConfig {
            speed,
            lockstep: true,
            ..VirtualConfig::default()
        })
        .unwrap_or_else(|e| panic!("{e}"));
        let mut host = Host::open(&dev.path()).unwrap_or_else(|e| panic!("{e}"));
        // The handshake is answered with the clock held at tick 0.
        get_info(&mut host);
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(
            dev.sim_time_us(),
            0,
            "{speed}: ticked before the first Ping"
        );
        host.send(&HostMessage::Command(Command::Ping { nonce: 0 }));
        let mut last = 0;
        let _ = host.recv_until(Duration::from_millis(400), |m| {
            last = tick_of(m).unwrap_or(last).max(last);
            false
        });
        // Up to the lead and no further (the last frame or two may wait in
        // the UART for a tick that is not granted).
        assert!((LEAD - 3..=LEAD).contains(&last), "{speed}: ran to {last}");
        assert_eq!(dev.sim_time_us(), u64::from(LEAD) * 4_000, "{speed}");
        // A command anchored at 25, sent late: applied right after tick
        // 25 + LEAD (its event carries that tick; the next Ping lets the UART
        // send it).
        host.send(&HostMessage::Command(Command::Ping { nonce: 25 }));
        host.send(&HostMessage::Command(Command::EmergencyStop));
        std::thread::sleep(Duration::from_millis(50));
        host.send(&HostMessage::Command(Command::Ping { nonce: 50 }));
        let got = host
            .recv_until(T, |m| {
                matches!(m, DeviceMessage::Event(e) if matches!(e.kind, EventKind::Fault { .. }))
            })
            .unwrap_or_else(|e| panic!("{speed}: {e}"));
        let Some(DeviceMessage::Event(e)) = got.last() else {
            panic!("{got:?}")
        };
        assert_eq!(e.tick, 25 + LEAD, "{speed}: {e:?}");
        dev.stop().unwrap_or_else(|e| panic!("{e}"));
    }
}
