//! `sledge-bench flash`: programming the MSP430F149 through mspdebug over
//! 4-wire JTAG, then checking that the board runs the image flashed (its
//! `Hello` build id against the ELF's `SLEDGE_BUILD_ID`).
//!
//! The F1xx parts have no Spy-Bi-Wire; mspdebug's FET drivers default to
//! Spy-Bi-Wire (`-j`: "Use JTAG, rather than Spy-Bi-Wire"; mspdebug
//! `ui/main.c`, `drivers/fet_core.c` `do_configure`), so every JTAG driver
//! gets `-j`. `rf2500` (eZ430, LaunchPad) only wires Spy-Bi-Wire and cannot
//! reach an F149: refused with the reason.

use std::path::{Path, PathBuf};

/// An mspdebug driver this command knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Driver {
    pub name: &'static str,
    /// What it is, for messages.
    pub what: &'static str,
    /// It can drive 4-wire JTAG (what an F149 needs).
    pub jtag: bool,
    /// It is reached through a tty (`-d DEVICE`), not only USB.
    pub tty: bool,
    /// The chip's ROM bootstrap loader over a serial port (no JTAG
    /// adapter: the bench's USB-serial adapter, DTR on RST, RTS on TCK).
    pub bsl: bool,
}

/// mspdebug's drivers for programming adapters (`mspdebug --help`).
pub const DRIVERS: &[Driver] = &[
    Driver {
        name: "uif",
        what: "TI MSP-FET430UIF",
        jtag: true,
        tty: true,
        bsl: false,
    },
    Driver {
        name: "olimex",
        what: "Olimex MSP430-JTAG-TINY",
        jtag: true,
        tty: true,
        bsl: false,
    },
    Driver {
        name: "olimex-v1",
        what: "Olimex MSP430-JTAG-TINY (V1)",
        jtag: true,
        tty: true,
        bsl: false,
    },
    Driver {
        name: "olimex-iso",
        what: "Olimex MSP430-JTAG-ISO",
        jtag: true,
        tty: true,
        bsl: false,
    },
    Driver {
        name: "olimex-iso-mk2",
        what: "Olimex MSP430-JTAG-ISO-MK2",
        jtag: true,
        tty: true,
        bsl: false,
    },
    Driver {
        name: "tilib",
        what: "TI MSP430.DLL (MSP-FET, eZ-FET) via libmsp430.so",
        jtag: true,
        tty: true,
        bsl: false,
    },
    Driver {
        name: "rf2500",
        what: "eZ430-RF2500 / LaunchPad eZ430 (Spy-Bi-Wire only)",
        jtag: false,
        tty: false,
        bsl: false,
    },
    Driver {
        name: "rom-bsl",
        what: "the F149's ROM bootstrap loader over the serial adapter (9600 8E1, mspdebug's \
               entry sequence DR,r,R,r,d,R on DTR = RST and RTS = TCK, mass erase, password)",
        jtag: false,
        tty: true,
        bsl: true,
    },
];

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum FlashError {
    #[error(
        "driver {0}: {1} speaks Spy-Bi-Wire only, and the MSP430F149 has no Spy-Bi-Wire \
         (4-wire JTAG only); use a JTAG adapter: {2}"
    )]
    SpyBiWireOnly(String, &'static str, String),
    #[error("unknown mspdebug driver {0:?}; JTAG drivers for the F149: {1}")]
    UnknownDriver(String, String),
    #[error("driver {0} is reached over USB only; drop --programmer {1}")]
    NoTty(String, String),
    #[error(
        "driver rom-bsl needs the serial port wired to the BSL (--programmer TTY or --port PATH)"
    )]
    BslNeedsTty,
    #[error("{0}: no such image (build it with `cargo xtask firmware build`)")]
    NoImage(PathBuf),
    #[error("{path}: not an MSP430 ELF image: {why}")]
    NotElf { path: PathBuf, why: String },
    #[error("{0}: no SLEDGE_BUILD_ID symbol (not the sledge firmware image?)")]
    NoBuildId(PathBuf),
}

fn jtag_names() -> String {
    DRIVERS
        .iter()
        .filter(|d| d.jtag || d.bsl)
        .map(|d| d.name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The driver named `name`, if it can program an F149.
pub fn driver(name: &str) -> Result<&'static Driver, FlashError> {
    let d = DRIVERS
        .iter()
        .find(|d| d.name == name)
        .ok_or_else(|| FlashError::UnknownDriver(name.to_string(), jtag_names()))?;
    if !d.jtag && !d.bsl {
        return Err(FlashError::SpyBiWireOnly(
            name.to_string(),
            d.what,
            jtag_names(),
        ));
    }
    Ok(d)
}

/// One program to run, argument by argument.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Invocation {
    pub program: String,
    pub args: Vec<String>,
}

impl Invocation {
    /// As a shell would take it (arguments with spaces quoted).
    pub fn shell(&self) -> String {
        std::iter::once(self.program.as_str())
            .chain(self.args.iter().map(String::as_str))
            .map(|a| {
                if a.is_empty() || a.contains(|c: char| c.is_whitespace() || "'\"$\\".contains(c)) {
                    format!("'{}'", a.replace('\'', r"'\''"))
                } else {
                    a.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// What `flash` runs: erase and program the ELF, then compare the flash
/// with it, in one mspdebug session over JTAG (the adapter releases the
/// chip on exit and it runs the new image).
pub fn mspdebug_commands(
    mspdebug: &str,
    driver: &Driver,
    programmer: Option<&str>,
    elf: &Path,
) -> Result<Vec<Invocation>, FlashError> {
    // The BSL is no JTAG: no -j, and only over a tty.
    let mut args = if driver.bsl {
        if programmer.is_none() {
            return Err(FlashError::BslNeedsTty);
        }
        Vec::new()
    } else {
        vec!["-j".to_string()]
    };
    if let Some(tty) = programmer {
        if !driver.tty {
            return Err(FlashError::NoTty(driver.name.into(), tty.into()));
        }
        args.push("-d".into());
        args.push(tty.into());
    }
    args.push(driver.name.into());
    let elf = elf.display().to_string();
    args.push(format!("prog {elf}"));
    args.push(format!("verify {elf}"));
    Ok(vec![Invocation {
        program: mspdebug.into(),
        args,
    }])
}

/// The build id the image reports in `Hello` (`SLEDGE_BUILD_ID`).
pub fn elf_build_id(elf: &Path) -> Result<u32, FlashError> {
    if !elf.exists() {
        return Err(FlashError::NoImage(elf.to_path_buf()));
    }
    let image = msp430_emu::Image::load(elf).map_err(|e| FlashError::NotElf {
        path: elf.to_path_buf(),
        why: e.to_string(),
    })?;
    image
        .build_id()
        .ok_or_else(|| FlashError::NoBuildId(elf.to_path_buf()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_jtag_driver_gets_dash_j_and_rf2500_is_refused() {
        for name in ["uif", "olimex", "olimex-iso", "tilib"] {
            let d = driver(name).unwrap();
            let cmds = mspdebug_commands("mspdebug", d, None, Path::new("/fw/img")).unwrap();
            assert_eq!(cmds.len(), 1);
            assert_eq!(cmds[0].args[0], "-j", "{name}");
            assert_eq!(cmds[0].args[1], name);
            assert_eq!(
                cmds[0].shell(),
                format!("mspdebug -j {name} 'prog /fw/img' 'verify /fw/img'")
            );
        }
        let e = driver("rf2500").unwrap_err();
        assert!(matches!(e, FlashError::SpyBiWireOnly(..)), "{e}");
        assert!(e.to_string().contains("Spy-Bi-Wire only"), "{e}");
        assert!(matches!(
            driver("nonesuch"),
            Err(FlashError::UnknownDriver(..))
        ));
        let d = driver("uif").unwrap();
        let c = mspdebug_commands("mspdebug", d, Some("/dev/ttyUSB3"), Path::new("a b")).unwrap();
        assert_eq!(
            c[0].shell(),
            "mspdebug -j -d /dev/ttyUSB3 uif 'prog a b' 'verify a b'"
        );
    }

    #[test]
    fn the_rom_bsl_goes_over_the_serial_port_without_dash_j() {
        let d = driver("rom-bsl").unwrap();
        let c = mspdebug_commands("mspdebug", d, Some("/dev/ttyUSB0"), Path::new("/fw/i")).unwrap();
        assert_eq!(
            c[0].shell(),
            "mspdebug -d /dev/ttyUSB0 rom-bsl 'prog /fw/i' 'verify /fw/i'"
        );
        assert_eq!(
            mspdebug_commands("mspdebug", d, None, Path::new("/fw/i")),
            Err(FlashError::BslNeedsTty)
        );
    }

    #[test]
    fn a_missing_image_says_how_to_build_it() {
        let e = elf_build_id(Path::new("/nonexistent/sledge-firmware")).unwrap_err();
        assert!(e.to_string().contains("cargo xtask firmware build"), "{e}");
    }
}
