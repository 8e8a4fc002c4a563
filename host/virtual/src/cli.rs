//! `sledge-bench virtual`: arguments and the serving loop with its stdin
//! test hooks (see the crate README).

use std::io::Write;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;

use sledge_core::model;
use sledge_plant::{PlantOverrides, PlantParams};

use crate::server::{spawn_pty_with, VirtualConfig, VirtualHandle};
use crate::{SimConfig, VirtualError, DEFAULT_BAUD, DEFAULT_COMPUTE_DELAY_US};

/// How fast the simulated clock runs against the wall clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Simulated seconds per wall second.
    Factor(f64),
    /// As fast as the host keeps up, paced by its frames (see the
    /// `server` module and the crate README).
    Max,
}

impl Default for Speed {
    fn default() -> Self {
        Speed::Factor(1.0)
    }
}

impl FromStr for Speed {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("max") {
            return Ok(Speed::Max);
        }
        match s.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => Ok(Speed::Factor(f)),
            _ => Err(format!(
                "speed must be a positive number or `max`, not `{s}`"
            )),
        }
    }
}

impl std::fmt::Display for Speed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Speed::Factor(x) => write!(f, "{x}"),
            Speed::Max => f.write_str("max"),
        }
    }
}

/// Options of the virtual device.
#[derive(Debug, Clone, clap::Args)]
pub struct VirtualArgs {
    /// Seed for the plant's noise and friction irregularities.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulated seconds per wall second, or `max`: as fast as the host
    /// keeps up, at most 50 ticks (200 ms) past its last frame or the tick
    /// in its last Ping, so its heartbeat feeds the move watchdog; after
    /// 100 ms without a host frame (or with no host) 2× real time.
    #[arg(long, default_value = "1")]
    pub speed: Speed,
    /// Serial rate the device's output is paced to (8N1), baud.
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    pub baud: u32,
    /// Keep a symlink to the current PTY slave at this path.
    #[arg(long)]
    pub link: Option<PathBuf>,
    /// Device id reported in Hello.
    #[arg(long, default_value_t = 0x5EED_0001)]
    pub device_id: u32,
    /// Extra mass on the sledge at start, g.
    #[arg(long, default_value_t = 0)]
    pub added_mass_g: u16,
    /// Layout angle Φ at start, degrees (+90 = vertical, slot 6 up).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub layout_angle_deg: f64,
    /// Glass cover open at start.
    #[arg(long)]
    pub glass_open: bool,
    /// Encoder counts per motor revolution of the simulated encoder alone
    /// (the core assumes the model's value: a mismatch test; for a
    /// resolution study use `--plant encoder_counts_per_rev=N`).
    #[arg(long, default_value_t = model::ENCODER_COUNTS_PER_REV)]
    pub encoder_counts: u32,
    /// Slot pitch of plant and core, mm.
    #[arg(long, default_value_t = model::SLOT_PITCH_M * 1e3)]
    pub slot_pitch_mm: f64,
    /// Where the sledge rests at power-up, mm from slot 1.
    #[arg(long, default_value_t = 2.5 * model::SLOT_PITCH_M * 1e3, allow_negative_numbers = true)]
    pub initial_position_mm: f64,
    /// Control-step compute time before new outputs apply, µs.
    #[arg(long, default_value_t = DEFAULT_COMPUTE_DELAY_US)]
    pub compute_delay_us: u32,
    /// The paper's ideal plant: no current noise, no friction irregularities.
    #[arg(long)]
    pub ideal: bool,
    /// Plant variation KEY=VALUE[,KEY=VALUE…], repeatable, applied after the
    /// options above: a key with its unit is absolute (`m_total_kg=0.4`),
    /// without it a factor (`m_total=0.7` = −30 %). Every plant parameter
    /// (an unknown key's error lists them) and `compute_delay_us`;
    /// `encoder_counts_per_rev` changes plant and core (resolution study),
    /// `plant_encoder_counts_per_rev` the plant alone (mismatch test).
    #[arg(long = "plant", value_name = "KEY=VALUE,…")]
    pub plant: Vec<PlantOverrides>,
    /// Lock step: the clock follows the host's Pings (at most 8 ticks past
    /// the last nonce, no wall-clock fallback) and every host frame lands
    /// 8 ticks after the nonce of the Ping before it, so a host that pings
    /// with ticks it has judged (as `sledge-bench run` does with its built-in device) gets the
    /// same run, tick for tick, at any `--speed` and machine load. Holds
    /// at power-up until that host's first Ping.
    #[arg(long, conflicts_with = "board")]
    pub lockstep: bool,
    /// Serve the emulated board: this MSP430 image (default: the one
    /// `cargo xtask firmware` built) running in the emulator with the plant
    /// on its pins, instead of the host-compiled core.
    #[arg(long, value_name = "ELF")]
    pub board: Option<Option<PathBuf>>,
}

impl Default for VirtualArgs {
    fn default() -> Self {
        Self {
            seed: 0,
            speed: Speed::default(),
            baud: DEFAULT_BAUD,
            link: None,
            device_id: 0x5EED_0001,
            added_mass_g: 0,
            layout_angle_deg: 0.0,
            glass_open: false,
            encoder_counts: model::ENCODER_COUNTS_PER_REV,
            slot_pitch_mm: model::SLOT_PITCH_M * 1e3,
            initial_position_mm: 2.5 * model::SLOT_PITCH_M * 1e3,
            compute_delay_us: DEFAULT_COMPUTE_DELAY_US,
            ideal: false,
            plant: Vec::new(),
            lockstep: false,
            board: None,
        }
    }
}

impl VirtualArgs {
    /// The configuration these arguments describe.
    pub fn config(&self) -> Result<VirtualConfig, VirtualError> {
        if self.baud == 0 {
            return Err(VirtualError::Config("baud must be positive".into()));
        }
        if self.encoder_counts == 0 {
            return Err(VirtualError::Config(
                "encoder counts must be positive".into(),
            ));
        }
        if !(self.slot_pitch_mm.is_finite() && self.slot_pitch_mm > 0.0) {
            return Err(VirtualError::Config("slot pitch must be positive".into()));
        }
        if self.compute_delay_us >= sledge_core::io::CONTROL_PERIOD_US {
            return Err(VirtualError::Config(
                "compute delay must be below the 4 ms period".into(),
            ));
        }
        for (name, v) in [
            ("layout angle", self.layout_angle_deg),
            ("initial position", self.initial_position_mm),
        ] {
            if !v.is_finite() {
                return Err(VirtualError::Config(format!("{name} must be finite")));
            }
        }
        let base = if self.ideal {
            PlantParams::ideal()
        } else {
            PlantParams::default()
        };
        let plant = PlantParams {
            encoder_counts_per_rev: self.encoder_counts,
            initial_position_m: self.initial_position_mm * 1e-3,
            added_mass_kg: f64::from(self.added_mass_g) * 1e-3,
            layout_angle_deg: self.layout_angle_deg,
            glass_open: self.glass_open,
            ..base
        };
        let mut sim = SimConfig {
            plant,
            seed: self.seed,
            compute_delay_us: self.compute_delay_us,
            device_id: self.device_id,
            baud: Some(self.baud),
            ..SimConfig::default()
        }
        .with_slot_pitch_m(self.slot_pitch_mm * 1e-3);
        for o in &self.plant {
            sim = sim
                .with_overrides(o)
                .map_err(|e| VirtualError::Config(e.to_string()))?;
        }
        sim.board_image = self
            .board
            .as_ref()
            .map(|p| p.clone().unwrap_or_else(crate::board::default_image));
        Ok(VirtualConfig {
            sim,
            speed: self.speed,
            link: self.link.clone(),
            lockstep: self.lockstep,
        })
    }
}

/// Serves a virtual device on a PTY until Ctrl-C / SIGTERM. Prints
/// `device: <slave path>` on stdout for the PTY (first line) and for every
/// new one after `unplug`; reads test hooks from stdin, one per line:
/// `unplug MS`, `garbage N`, `reset`.
pub async fn serve(args: VirtualArgs) -> Result<(), VirtualError> {
    let config = args.config()?;
    let handle = spawn_pty_with(config, |path| {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "device: {}", path.display());
        let _ = out.flush();
    })?;
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    // A plain thread, not `tokio::io::stdin`: a pending read on tokio's
    // blocking pool would keep the runtime from shutting down on SIGTERM.
    let (tx, mut lines) = tokio::sync::mpsc::unbounded_channel::<String>();
    std::thread::Builder::new()
        .name("sledge-virtual-stdin".into())
        .spawn(move || {
            for line in std::io::stdin().lines() {
                let Ok(l) = line else { return };
                if tx.send(l).is_err() {
                    return;
                }
            }
        })
        .map_err(|e| VirtualError::Thread(e.to_string()))?;
    let mut stdin_open = true;
    let mut alive = tokio::time::interval(std::time::Duration::from_millis(200));
    loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break,
            _ = term.recv() => break,
            // The device thread ended on an error: report it, do not linger.
            _ = alive.tick() => if handle.is_finished() { break },
            line = lines.recv(), if stdin_open => match line {
                Some(l) => hook(&handle, &l),
                // No more hooks; keep serving.
                None => stdin_open = false,
            },
        }
    }
    tokio::task::spawn_blocking(move || handle.stop())
        .await
        .map_err(|e| VirtualError::Thread(e.to_string()))?
}

/// A test hook read from stdin.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Hook {
    Unplug(Duration),
    Garbage(usize),
    Reset,
}

pub(crate) fn parse_hook(line: &str) -> Result<Hook, String> {
    let mut words = line.split_whitespace();
    let cmd = words.next().unwrap_or("");
    let arg = words.next();
    let number = |what: &str| -> Result<u64, String> {
        arg.and_then(|a| a.parse::<u64>().ok())
            .ok_or_else(|| format!("`{cmd}` needs {what}"))
    };
    let hook = match cmd {
        "unplug" => Hook::Unplug(Duration::from_millis(number("a duration in ms")?)),
        "garbage" => Hook::Garbage(number("a byte count")?.min(1 << 20) as usize),
        "reset" => Hook::Reset,
        other => {
            return Err(format!(
                "unknown hook `{other}` (unplug MS | garbage N | reset)"
            ))
        }
    };
    if words.next().is_some() || (hook == Hook::Reset && arg.is_some()) {
        return Err(format!("too many arguments in `{line}`"));
    }
    Ok(hook)
}

fn hook(handle: &VirtualHandle, line: &str) {
    if line.trim().is_empty() {
        return;
    }
    match parse_hook(line) {
        Ok(Hook::Unplug(d)) => handle.unplug(d),
        Ok(Hook::Garbage(n)) => handle.garbage(n),
        Ok(Hook::Reset) => handle.reset(),
        Err(e) => tracing::warn!("{e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hooks_parse() {
        assert_eq!(
            parse_hook("unplug 250"),
            Ok(Hook::Unplug(Duration::from_millis(250)))
        );
        assert_eq!(parse_hook("  garbage 17 "), Ok(Hook::Garbage(17)));
        assert_eq!(parse_hook("reset"), Ok(Hook::Reset));
        assert!(parse_hook("unplug").is_err());
        assert!(parse_hook("unplug -3").is_err());
        assert!(parse_hook("garbage x").is_err());
        assert!(parse_hook("reset now").is_err());
        assert!(parse_hook("explode").is_err());
    }

    #[test]
    fn speed_parses() {
        assert_eq!("max".parse::<Speed>(), Ok(Speed::Max));
        assert_eq!("10".parse::<Speed>(), Ok(Speed::Factor(10.0)));
        assert!("0".parse::<Speed>().is_err());
        assert!("-1".parse::<Speed>().is_err());
        assert!("fast".parse::<Speed>().is_err());
    }

    #[test]
    fn args_parse_and_validate() {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            v: VirtualArgs,
        }
        let cli = Cli::try_parse_from([
            "x",
            "--speed",
            "max",
            "--layout-angle-deg",
            "-90",
            "--added-mass-g",
            "300",
            "--slot-pitch-mm",
            "100",
        ])
        .unwrap_or_else(|e| panic!("{e}"));
        let c = cli.v.config().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.speed, Speed::Max);
        assert_eq!(c.sim.plant.layout_angle_deg, -90.0);
        assert!((c.sim.plant.added_mass_kg - 0.3).abs() < 1e-12);
        assert_eq!(c.sim.device.slot_pitch_um, 100_000);
        assert!((c.sim.plant.slot_pitch_m - 0.1).abs() < 1e-12);
        let defaults = Cli::try_parse_from(["x"]).unwrap_or_else(|e| panic!("{e}"));
        let d = defaults.v.config().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            d.sim.device.slot_pitch_um,
            sledge_core::device::SLOT_PITCH_UM
        );
        let cli = Cli::try_parse_from([
            "x",
            "--plant",
            "m_total=0.7,f_coulomb_n=2",
            "--plant",
            "encoder_counts_per_rev=500",
            "--plant",
            "compute_delay_us=300",
        ])
        .unwrap_or_else(|e| panic!("{e}"));
        let c = cli.v.config().unwrap_or_else(|e| panic!("{e}"));
        assert!((c.sim.plant.m_total_kg - 0.7 * model::M_TOTAL_KG).abs() < 1e-12);
        assert_eq!(c.sim.plant.f_coulomb_n, 2.0);
        assert_eq!(c.sim.plant.encoder_counts_per_rev, 500);
        assert!(c.sim.encoder_study);
        assert_eq!(c.sim.compute_delay_us, 300);
        let err = Cli::try_parse_from(["x", "--plant", "mass=0.7"])
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("unknown plant parameter `mass`"), "{err}");
        assert!(VirtualArgs {
            baud: 0,
            ..VirtualArgs::default()
        }
        .config()
        .is_err());
        assert!(VirtualArgs {
            compute_delay_us: 4_000,
            ..VirtualArgs::default()
        }
        .config()
        .is_err());
    }
}
