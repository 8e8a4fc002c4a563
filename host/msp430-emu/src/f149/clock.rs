//! Basic Clock module (SLAU049 chapter 4): the DCO with its RSEL/DCO
//! steps, the 8 MHz XT2 crystal with its start-up time and fault, the
//! 32.768 kHz LFXT1 crystal as ACLK, and MCLK/SMCLK selection with their
//! dividers. MCLK falls back to the DCO when XT2 fails; SMCLK stops.

/// Board crystals.
pub const XT2_HZ: u64 = 8_000_000;
pub const LFXT1_HZ: u64 = 32_768;
/// The DCO at its reset setting (RSEL = 4, DCO = 3), SLAS272 typical.
pub const DCO_RESET_HZ: f64 = 800_000.0;
/// Ratio of one RSEL step and one DCO step (SLAS272: S_RSEL ≈ 1.55 at
/// 3 V, S_DCO ≈ 1.12).
pub const RSEL_STEP: f64 = 1.55;
pub const DCO_STEP: f64 = 1.12;

const PS_PER_S: u64 = 1_000_000_000_000;

pub const XT2OFF: u8 = 0x80;

#[derive(Debug, Clone)]
pub struct Clocks {
    pub dcoctl: u8,
    pub bcsctl1: u8,
    pub bcsctl2: u8,
    /// When XT2OFF was last cleared, ps.
    xt2_on_at: Option<u64>,
    /// Crystal start-up time, ps.
    pub xt2_startup_ps: u64,
    /// The crystal does not oscillate (a board fault to test the fallback).
    pub xt2_dead: bool,
}

impl Clocks {
    pub fn new() -> Self {
        Self {
            dcoctl: 0x60,
            bcsctl1: 0x84,
            bcsctl2: 0,
            xt2_on_at: None,
            xt2_startup_ps: 2_000_000_000,
            xt2_dead: false,
        }
    }

    /// PUC: the module's registers to their reset values (the crystal keeps
    /// its settings).
    pub fn puc(&mut self) {
        let (startup, dead) = (self.xt2_startup_ps, self.xt2_dead);
        *self = Self::new();
        self.xt2_startup_ps = startup;
        self.xt2_dead = dead;
    }

    pub fn write_bcsctl1(&mut self, v: u8, t: u64) {
        if self.bcsctl1 & XT2OFF != 0 && v & XT2OFF == 0 {
            self.xt2_on_at = Some(t);
        }
        if v & XT2OFF != 0 {
            self.xt2_on_at = None;
        }
        self.bcsctl1 = v;
    }

    pub fn dco_ps(&self) -> u64 {
        let rsel = f64::from(self.bcsctl1 & 7);
        let dco = f64::from(self.dcoctl >> 5);
        let hz = DCO_RESET_HZ * RSEL_STEP.powf(rsel - 4.0) * DCO_STEP.powf(dco - 3.0);
        (PS_PER_S as f64 / hz).round() as u64
    }

    pub fn xt2_ready_at(&self) -> Option<u64> {
        if self.xt2_dead {
            return None;
        }
        self.xt2_on_at.map(|t| t + self.xt2_startup_ps)
    }

    pub fn xt2_running(&self, t: u64) -> bool {
        self.xt2_ready_at().is_some_and(|r| t >= r)
    }

    /// Oscillator fault: XT2 on (or selected) but not oscillating.
    pub fn fault(&self, t: u64) -> bool {
        let selected = self.bcsctl2 >> 6 == 2 || self.bcsctl2 & 0x08 != 0;
        (self.bcsctl1 & XT2OFF == 0 || selected) && !self.xt2_running(t)
    }

    pub fn aclk_ps(&self) -> u64 {
        let div = 1u64 << ((self.bcsctl1 >> 4) & 3);
        PS_PER_S * div / LFXT1_HZ
    }

    pub fn mclk_ps(&self, t: u64) -> u64 {
        let div = 1u64 << ((self.bcsctl2 >> 4) & 3);
        let src = match self.bcsctl2 >> 6 {
            2 if self.xt2_running(t) => PS_PER_S / XT2_HZ,
            3 => PS_PER_S / LFXT1_HZ,
            _ => self.dco_ps(),
        };
        src * div
    }

    /// `None` when SMCLK's source (XT2) is not running.
    pub fn smclk_ps(&self, t: u64) -> Option<u64> {
        let div = 1u64 << ((self.bcsctl2 >> 1) & 3);
        let src = if self.bcsctl2 & 0x08 != 0 {
            if !self.xt2_running(t) {
                return None;
            }
            PS_PER_S / XT2_HZ
        } else {
            self.dco_ps()
        };
        Some(src * div)
    }
}

impl Default for Clocks {
    fn default() -> Self {
        Self::new()
    }
}
