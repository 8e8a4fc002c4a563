//! Link behaviour against a scripted in-process device over `tokio::io::duplex`.

use super::*;
use sledge_protocol::SCHEMA_FINGERPRINT;
use sledge_protocol::{
    decode, Ack, ControllerConfig, DeviceKind, FirmwareVersion, Flags, Mode, ModeRequest,
    SledgeState, Telemetry,
};
use sledge_protocol::{encode, MAX_FRAME_LEN};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

fn hello(fingerprint: u32) -> DeviceMessage {
    DeviceMessage::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
        schema_fingerprint: fingerprint,
        firmware_version: FirmwareVersion {
            major: 0,
            minor: 1,
            patch: 0,
        },
        build_id: 0xabcd,
        device_id: 7,
        device_kind: DeviceKind::Virtual,
        control_period_us: 4000,
        telemetry_rate_hz: 250,
        mode_request: ModeRequest::Auto,
        controller: ControllerConfig::OpenLoop { voltage_mv: 0 },
        slot_pitch_um: 110_000,
        watchdog_ms: 500,
    })
}

fn telemetry(tick: u32) -> DeviceMessage {
    DeviceMessage::Telemetry(Telemetry {
        tick,
        position_um: 0,
        speed_um_s: 0,
        speed_setpoint_um_s: 0,
        current_ma: 0,
        voltage_mv: 0,
        duty_permille: 0,
        mode: Mode::Slow,
        controller: sledge_protocol::ControllerKind::OpenLoop,
        state: SledgeState::Idle,
        target_slot: 1,
        flags: Flags(0),
    })
}

/// How the scripted device behaves.
#[derive(Clone, Copy)]
struct Script {
    fingerprint: u32,
    /// Ignore the first N commands (to force retries).
    drop_first: usize,
    /// Telemetry frames to stream after the handshake.
    telemetry_then_hangup: Option<u32>,
    /// Hang up after the telemetry.
    hangup: bool,
}

/// What the device saw, for assertions.
#[derive(Default)]
struct Seen {
    seqs: Vec<u16>,
    pings: usize,
}

async fn device(mut io: DuplexStream, script: Script, seen: Arc<Mutex<Seen>>) {
    let mut split = Splitter::new();
    let mut out_seq = 0u16;
    let mut dropped = 0;
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut frame = |msg: DeviceMessage| {
        out_seq = out_seq.wrapping_add(1);
        let n = encode(out_seq, &msg, &mut buf).unwrap();
        buf[..n].to_vec()
    };
    let mut tick = 0;
    loop {
        while let Some(Ok(raw)) = split.next_frame() {
            let f = decode::<HostMessage>(&raw).unwrap();
            seen.lock().unwrap().seqs.push(f.header.seq);
            if matches!(f.message, HostMessage::Command(Command::Ping { .. })) {
                seen.lock().unwrap().pings += 1;
            } else if dropped < script.drop_first {
                dropped += 1;
                continue;
            }
            let ack = DeviceMessage::Ack(Ack { seq: f.header.seq });
            if io.write_all(&frame(ack)).await.is_err() {
                return;
            }
            if matches!(f.message, HostMessage::Command(Command::GetInfo)) {
                if io
                    .write_all(&frame(hello(script.fingerprint)))
                    .await
                    .is_err()
                {
                    return;
                }
                if let Some(n) = script.telemetry_then_hangup {
                    for _ in 0..n {
                        tick += 1;
                        if io.write_all(&frame(telemetry(tick))).await.is_err() {
                            return;
                        }
                    }
                    if script.hangup {
                        return; // drop: EOF on the host side
                    }
                }
            }
        }
        let mut chunk = [0u8; 512];
        match io.read(&mut chunk).await {
            Ok(0) | Err(_) => return,
            Ok(n) => split.extend(&chunk[..n]),
        }
    }
}

/// A connector that hands out a fresh duplex to a new scripted device on each call.
fn connector(script: Script, seen: Arc<Mutex<Seen>>, opens: Arc<Mutex<u32>>) -> Connector {
    Box::new(move || {
        let seen = seen.clone();
        let opens = opens.clone();
        Box::pin(async move {
            *opens.lock().unwrap() += 1;
            let (host, dev) = tokio::io::duplex(4096);
            tokio::spawn(device(dev, script, seen));
            Ok(Box::new(host) as BoxTransport)
        })
    })
}

fn fast_cfg() -> LinkConfig {
    LinkConfig {
        ack_timeout: Duration::from_millis(40),
        reconnect_backoff_start: Duration::from_millis(5),
        reconnect_deadline: Duration::from_secs(2),
        ..LinkConfig::default()
    }
}

fn good_script() -> Script {
    Script {
        fingerprint: SCHEMA_FINGERPRINT,
        drop_first: 0,
        telemetry_then_hangup: None,
        hangup: false,
    }
}

#[tokio::test(start_paused = true)]
async fn handshake_checks_the_schema_fingerprint() {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let opens = Arc::new(Mutex::new(0));
    let good = good_script();
    let link = LinkHandle::connect(connector(good, seen.clone(), opens.clone()), fast_cfg())
        .await
        .unwrap();
    assert_eq!(link.hello().unwrap().build_id, 0xabcd);
    assert!(link.is_connected());

    let bad = Script {
        fingerprint: SCHEMA_FINGERPRINT ^ 1,
        ..good
    };
    let err = LinkHandle::connect(connector(bad, seen, opens), fast_cfg())
        .await
        .err()
        .unwrap();
    let text = err.to_string();
    assert!(matches!(err, LinkError::Incompatible(_)), "{text}");
    assert!(
        text.contains(&format!("{:#010x}", SCHEMA_FINGERPRINT)),
        "{text}"
    );
    assert!(
        text.contains(&format!("{:#010x}", SCHEMA_FINGERPRINT ^ 1)),
        "{text}"
    );
}

#[tokio::test(start_paused = true)]
async fn retries_reuse_the_sequence_number() {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let opens = Arc::new(Mutex::new(0));
    let script = Script {
        drop_first: 2,
        ..good_script()
    };
    let link = LinkHandle::connect(connector(script, seen.clone(), opens), fast_cfg())
        .await
        .unwrap();
    assert_eq!(link.counters().retries, 2);
    let seqs = seen.lock().unwrap().seqs.clone();
    assert!(seqs.len() >= 3);
    assert!(seqs[..3].iter().all(|&s| s == seqs[0]), "{seqs:?}");
}

#[tokio::test(start_paused = true)]
async fn no_answer_is_a_bounded_error() {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let opens = Arc::new(Mutex::new(0));
    let script = Script {
        drop_first: usize::MAX,
        ..good_script()
    };
    let cfg = LinkConfig {
        retries: 2,
        ..fast_cfg()
    };
    match LinkHandle::connect(connector(script, seen.clone(), opens), cfg).await {
        Err(LinkError::NoHandshake { attempts, .. }) => assert_eq!(attempts, 3),
        Err(other) => panic!("{other}"),
        Ok(_) => panic!("connected to a mute device"),
    }
}

#[tokio::test(start_paused = true)]
async fn eof_is_link_lost_and_the_task_reconnects_on_its_own() {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let opens = Arc::new(Mutex::new(0));
    let script = Script {
        telemetry_then_hangup: Some(60),
        hangup: true,
        ..good_script()
    };
    let events = Arc::new(Mutex::new(Vec::new()));
    let link = LinkHandle::connect(connector(script, seen.clone(), opens.clone()), fast_cfg())
        .await
        .unwrap();
    let ev = events.clone();
    let mut frames = link
        .attach(Some(Box::new(move |t| {
            if let Tap::Event { event, .. } = t {
                ev.lock().unwrap().push(event);
            }
        })))
        .await;
    // The first connection's frames may all come before `attach`; from
    // the first reconnect on, every frame before the loss comes first.
    let mut telemetry = 0;
    let mut order: Vec<String> = vec![];
    loop {
        match tokio::time::timeout(Duration::from_secs(2), frames.recv()).await {
            Ok(Some(LinkItem::Frame(f))) => {
                if matches!(f.message, DeviceMessage::Telemetry(_))
                    && order.last().is_some_and(|o| o == "up")
                {
                    telemetry += 1
                }
            }
            Ok(Some(LinkItem::Lost(why))) => {
                if order.last().is_some_and(|o| o == "up") {
                    break;
                }
                order.push(format!("lost: {why}"));
            }
            Ok(Some(LinkItem::Up(_))) => order.push("up".into()),
            other => panic!("{other:?} after {order:?}"),
        }
    }
    assert_eq!(telemetry, 60);
    assert!(link.counters().reconnects >= 1);
    assert!(*opens.lock().unwrap() >= 2);
    let events = events.lock().unwrap();
    assert!(events.iter().any(|e| matches!(e, LinkEvent::Lost { .. })));
    assert!(events
        .iter()
        .any(|e| matches!(e, LinkEvent::Reconnected { .. })));
}

#[tokio::test(start_paused = true)]
async fn a_port_that_stays_away_is_an_open_error_or_a_bounded_wait() {
    let fails = || -> Connector {
        Box::new(|| Box::pin(async { Err(io::Error::new(io::ErrorKind::NotFound, "unplugged")) }))
    };
    match LinkHandle::connect(fails(), fast_cfg()).await {
        Err(LinkError::Open(e)) => assert!(e.to_string().contains("unplugged")),
        Err(other) => panic!("{other}"),
        Ok(_) => panic!("connected to nothing"),
    }
    // The daemon's form keeps trying; waiting for it is bounded.
    let link = LinkHandle::spawn(fails(), fast_cfg());
    match link.wait_up(Duration::from_millis(100)).await {
        Err(LinkError::ReconnectFailed(_, why)) => assert!(why.contains("unplugged"), "{why}"),
        other => panic!("{other:?}"),
    }
    assert!(link.status().reconnect_attempts >= 2);
    // Shutdown ends the task at once, even between attempts.
    link.shutdown();
    tokio::time::timeout(Duration::from_secs(1), link.closed())
        .await
        .expect("the link task did not end on shutdown");
    assert_eq!(link.status().state, LinkState::Closed);
}

#[tokio::test(start_paused = true)]
async fn status_never_waits_for_a_command_and_answers_match_their_seq() {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let opens = Arc::new(Mutex::new(0));
    let link = LinkHandle::connect(connector(good_script(), seen.clone(), opens), fast_cfg())
        .await
        .unwrap();
    // Two handles, commands in flight together: each gets its own answer.
    let other = link.clone();
    let (a, b) = tokio::join!(
        link.command(HostMessage::Command(Command::Release)),
        other.command(HostMessage::Command(Command::Clamp)),
    );
    assert_eq!(a.unwrap(), Answer::Ack);
    assert_eq!(b.unwrap(), Answer::Ack);

    // A device that stops answering: the command waits its retries, the
    // status is readable all along.
    let seen2 = Arc::new(Mutex::new(Seen::default()));
    let script = Script {
        drop_first: 4, // GetInfo is answered after 3 drops; then one more
        ..good_script()
    };
    let cfg = LinkConfig {
        retries: 5,
        ack_timeout: Duration::from_millis(100),
        ..fast_cfg()
    };
    let link = LinkHandle::connect(connector(script, seen2, Arc::new(Mutex::new(0))), cfg)
        .await
        .unwrap();
    let waiting = link.clone();
    let cmd = tokio::spawn(async move {
        waiting
            .command(HostMessage::Command(Command::Release))
            .await
    });
    tokio::time::sleep(Duration::from_millis(30)).await;
    let started = Instant::now();
    for _ in 0..1000 {
        assert!(link.status().is_up());
    }
    assert!(started.elapsed() < Duration::from_millis(50));
    assert_eq!(cmd.await.unwrap().unwrap(), Answer::Ack);
}

#[tokio::test(start_paused = true)]
async fn heartbeat_follows_device_ticks() {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let opens = Arc::new(Mutex::new(0));
    let script = Script {
        telemetry_then_hangup: Some(100),
        ..good_script()
    };
    let cfg = LinkConfig {
        // Far away: only device ticks can trigger pings here.
        ping_wall_floor: Duration::from_secs(60),
        ..fast_cfg()
    };
    let link = LinkHandle::connect(connector(script, seen.clone(), opens), cfg)
        .await
        .unwrap();
    let mut status = link.watch_status();
    // Ticks 1, 26, 51, 76: one ping per 25 device ticks.
    tokio::time::timeout(
        Duration::from_secs(2),
        status.wait_for(|s| s.counters.pings >= 4),
    )
    .await
    .unwrap()
    .unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert_eq!(link.counters().pings, 4);
    assert_eq!(seen.lock().unwrap().pings, 4);
}
