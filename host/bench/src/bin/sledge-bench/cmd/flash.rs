//! `sledge-bench flash`: program the board through mspdebug over JTAG,
//! then check the board's `Hello` build id against the image's.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use sledge_bench::flash;
use sledge_link::{serial_connector, LinkConfig, LinkHandle};

use crate::port::PortArgs;

/// Program the MSP430F149 with mspdebug over 4-wire JTAG (`-j`), then check
/// that the board on `--port` reports the image's build id.
#[derive(clap::Args, Debug)]
pub struct FlashArgs {
    /// The image (default: the one `cargo xtask firmware build` wrote).
    pub elf: Option<PathBuf>,
    /// mspdebug driver of the JTAG adapter: uif (MSP-FET430UIF), olimex,
    /// olimex-v1, olimex-iso, olimex-iso-mk2, tilib; or rom-bsl, the
    /// chip's ROM bootstrap loader through the serial port (`--port`).
    /// rf2500 is Spy-Bi-Wire only and cannot program an F149.
    #[arg(long, default_value = "uif")]
    pub driver: String,
    /// The adapter's tty (mspdebug -d), when it is not found over USB.
    #[arg(long, value_name = "TTY")]
    pub programmer: Option<String>,
    /// Print the commands instead of running them.
    #[arg(long)]
    pub dry_run: bool,
    /// The mspdebug program.
    #[arg(long, default_value = "mspdebug", env = "SLEDGE_MSPDEBUG")]
    pub mspdebug: String,
    /// The bench's serial port to the board: after flashing, its `Hello`
    /// build id must be the image's (skipped without a port).
    #[command(flatten)]
    pub port: PortArgs,
}

impl FlashArgs {
    pub async fn run(self) -> Result<i32> {
        let elf = self
            .elf
            .clone()
            .unwrap_or_else(sledge_virtual::board::default_image);
        let elf = std::path::absolute(&elf).unwrap_or(elf);
        let driver = flash::driver(&self.driver)?;
        let spec = self.port.spec()?;
        // The BSL is reached through the bench's own serial port.
        let programmer = match (&self.programmer, &spec) {
            (Some(p), _) => Some(p.clone()),
            (None, Some(sledge_link::ports::PortSpec::Path(p))) if driver.bsl => Some(p.clone()),
            _ => None,
        };
        let cmds = flash::mspdebug_commands(&self.mspdebug, driver, programmer.as_deref(), &elf)?;
        if self.dry_run {
            let id = flash::elf_build_id(&elf)
                .map(|b| format!("{b:08x}"))
                .unwrap_or_else(|e| format!("unknown ({e})"));
            for c in &cmds {
                sledge_bench::say!("{}", c.shell());
            }
            match &spec {
                Some(s) => {
                    sledge_bench::say!(
                        "# then: GetInfo on {s} at {} baud, expect build id {id}",
                        self.port.baud
                    );
                }
                None => {
                    sledge_bench::say!(
                        "# then: no --port, the board's build id (expected {id}) is not checked"
                    );
                }
            }
            return Ok(0);
        }
        let want = flash::elf_build_id(&elf)?;
        for c in &cmds {
            sledge_bench::note!("flash: {}", c.shell());
            let status = tokio::process::Command::new(&c.program)
                .args(&c.args)
                .status()
                .await
                .with_context(|| format!("running {}", c.program))?;
            if !status.success() {
                bail!("{} failed ({status})", c.shell());
            }
        }
        let Some(spec) = spec else {
            sledge_bench::note!(
                "flash: programmed and verified build {want:08x}; give --port to check that the \
                 board runs it"
            );
            return Ok(0);
        };
        // The board boots after mspdebug releases it.
        tokio::time::sleep(Duration::from_millis(500)).await;
        let link = LinkHandle::connect(
            serial_connector(spec.clone(), self.port.baud),
            LinkConfig::default(),
        )
        .await
        .with_context(|| format!("checking the board on {spec}"))?;
        let got = link.hello().map(|h| h.build_id);
        link.shutdown();
        link.closed().await;
        match got {
            Some(b) if b == want => {
                sledge_bench::note!("flash: the board on {spec} runs build {b:08x}, the image's");
                Ok(0)
            }
            Some(b) => {
                sledge_bench::note!(
                    "flash: the board on {spec} runs build {b:08x}, not the image's {want:08x} \
                     (flashing did not take, or another board is on this port)"
                );
                Ok(1)
            }
            None => bail!("the board on {spec} did not say Hello"),
        }
    }
}
