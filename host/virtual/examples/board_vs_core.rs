//! The same move on the emulated board and on the host-compiled core, in
//! process with the same host frames at the same periods: prints the
//! cruise speed of both, period by period, to compare them.
//!
//! `cargo run --release -p sledge-virtual --example board_vs_core [ELF]`

use sledge_protocol::{
    encode, Accumulator, Command, DeviceMessage, HostMessage, ModeRequest, SledgeState,
    MAX_FRAME_LEN,
};
use sledge_virtual::board::{default_image, BoardSim};
use sledge_virtual::{SimConfig, Simulation};

trait Dev {
    fn step(&mut self);
    fn rx(&mut self, b: &[u8]);
    fn out(&mut self) -> Vec<u8>;
    /// `DUMP=1`: the emulated image's `DEVICE` static (hex), else nothing.
    fn dump(&self) {}
}
impl Dev for Simulation {
    fn step(&mut self) {
        self.step_period();
    }
    fn rx(&mut self, b: &[u8]) {
        self.receive(b);
    }
    fn out(&mut self) -> Vec<u8> {
        self.take_output()
    }
}
impl Dev for BoardSim {
    fn dump(&self) {
        if std::env::var_os("DUMP").is_none() {
            return;
        }
        let (a, n) = (0x020Cu16, 0x0350u16);
        let bytes: Vec<String> = (a..a + n)
            .map(|x| format!("{:02x}", self.chip().peek(x)))
            .collect();
        for (i, c) in bytes.chunks(16).enumerate() {
            println!("DUMP {:04x}: {}", usize::from(a) + 16 * i, c.join(" "));
        }
    }
    fn step(&mut self) {
        self.step_period().expect("emulated board");
    }
    fn rx(&mut self, b: &[u8]) {
        self.receive(b);
    }
    fn out(&mut self) -> Vec<u8> {
        self.take_output()
    }
}

/// (period, speed µm/s, setpoint, duty ‰, state) of every telemetry frame.
fn run(d: &mut dyn Dev) -> Vec<(u64, i32, i32, i16, SledgeState)> {
    let mut acc: Accumulator = Accumulator::new();
    let mut seq = 0u16;
    let mut send = |d: &mut dyn Dev, m: HostMessage| {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(seq, &m, &mut buf).unwrap();
        seq += 1;
        d.rx(&buf[..n]);
    };
    let mut rows = Vec::new();
    let mut moved = None;
    for p in 0..2_500u64 {
        if p % 25 == 0 {
            send(d, HostMessage::Command(Command::Ping { nonce: p as u32 }));
        }
        d.step();
        for f in acc.feed::<DeviceMessage>(&d.out()).flatten() {
            if let DeviceMessage::Telemetry(t) = f.message {
                rows.push((
                    p,
                    t.speed_um_s,
                    t.speed_setpoint_um_s,
                    t.duty_permille,
                    t.state,
                ));
                if moved.is_none() && t.state == SledgeState::Idle {
                    moved = Some(p);
                }
            }
        }
        if moved == Some(p) {
            if std::env::var_os("SELECT").is_some() {
                // SHIFT=k: k Pings first, moving the select ~1 ms per Ping
                // relative to the tick.
                let shift: u32 = std::env::var("SHIFT")
                    .ok()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or(0);
                for i in 0..shift {
                    send(d, HostMessage::Command(Command::Ping { nonce: 9_000 + i }));
                }
                // What `sledge-bench run` does first: select the preset.
                send(
                    d,
                    HostMessage::Command(Command::SelectController(
                        sledge_protocol::ControllerConfig::PiAntiWindup {
                            kp_uv_per_mm_s: 229_670,
                            ti_us: 34_403,
                            ka_ppm: 10_000_000,
                        },
                    )),
                );
                for _ in 0..25 {
                    d.step();
                    d.out();
                }
                d.dump();
            }
            send(d, HostMessage::Command(Command::SetMode(ModeRequest::Fast)));
            send(d, HostMessage::Command(Command::MoveTo { slot: 6 }));
            moved = Some(u64::MAX);
        }
    }
    rows
}

fn main() {
    let elf = std::env::args()
        .nth(1)
        .map(Into::into)
        .unwrap_or_else(default_image);
    let cfg = SimConfig::default();
    let mut core = Simulation::new(cfg.clone());
    let mut board = BoardSim::new(cfg, &elf).expect("image");
    for (name, rows) in [("core", run(&mut core)), ("board", run(&mut board))] {
        let cruise: Vec<_> = rows
            .iter()
            .filter(|r| r.4 == SledgeState::Cruising)
            .collect();
        let max = cruise.iter().map(|r| r.1.abs()).max().unwrap_or(0);
        let min = cruise.iter().map(|r| r.1.abs()).min().unwrap_or(0);
        println!(
            "{name}: {} cruise samples, speed {min}..{max} µm/s",
            cruise.len()
        );
        for r in cruise.iter().take(40) {
            println!("  {name} {} {} {} {}", r.0, r.1, r.2, r.3);
        }
    }
}
