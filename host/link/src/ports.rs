//! Finding the board: by path, or by USB identity so a re-enumerated adapter
//! (ttyUSB0 → ttyUSB1 after a replug) is still found.

use serde::Serialize;
use std::fmt;
use std::str::FromStr;

/// How the user named the port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PortSpec {
    /// A device path such as `/dev/ttyUSB0` or a PTY slave.
    Path(String),
    /// `VID:PID[:SERIAL]`, hex VID/PID as `lsusb` prints them.
    Usb(UsbId),
    /// `tcp://HOST:PORT`: a serial port exported as raw TCP (ser2net's
    /// `raw` mode, labgrid's `NetworkSerialPort`); `HOST:PORT` here.
    Tcp(String),
}

impl PortSpec {
    /// `--port`'s value: `tcp://HOST:PORT` is a remote port, anything else
    /// a device path. RFC 2217 (`rfc2217://`, telnet with serial
    /// control) is refused: export the port as raw TCP instead.
    pub fn parse(s: &str) -> Result<PortSpec, PortError> {
        if let Some(addr) = s.strip_prefix("tcp://") {
            let addr = addr.trim_end_matches('/');
            let ok = addr
                .rsplit_once(':')
                .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok_and(|p| p > 0));
            if !ok {
                return Err(PortError::BadAddress(s.to_string()));
            }
            return Ok(PortSpec::Tcp(addr.to_string()));
        }
        if s.starts_with("rfc2217://") || s.starts_with("telnet://") {
            return Err(PortError::Rfc2217(s.to_string()));
        }
        Ok(PortSpec::Path(s.to_string()))
    }
}

impl fmt::Display for PortSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PortSpec::Path(p) => f.write_str(p),
            PortSpec::Usb(id) => write!(f, "{id}"),
            PortSpec::Tcp(addr) => write!(f, "tcp://{addr}"),
        }
    }
}

/// A USB serial adapter's identity.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsbId {
    pub vid: u16,
    pub pid: u16,
    pub serial: Option<String>,
}

impl fmt::Display for UsbId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:04x}:{:04x}", self.vid, self.pid)?;
        if let Some(s) = &self.serial {
            write!(f, ":{s}")?;
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PortError {
    #[error("device identity {0:?} is not VID:PID[:SERIAL] with hex VID and PID")]
    BadIdentity(String),
    #[error("{0:?} is not tcp://HOST:PORT")]
    BadAddress(String),
    #[error(
        "{0}: RFC 2217 is not supported; export the port as raw TCP (ser2net: \
         `accepter: tcp,PORT` with `connector: serialdev,...` and no `telnet`; \
         labgrid's NetworkSerialPort does) and give tcp://HOST:PORT"
    )]
    Rfc2217(String),
    #[error("cannot list serial ports: {0}")]
    List(String),
    #[error("no serial port matches {0}")]
    NotFound(String),
    #[error("{spec} matches several ports ({}); add the serial number", .candidates.join(", "))]
    Ambiguous {
        spec: String,
        candidates: Vec<String>,
    },
}

impl FromStr for UsbId {
    type Err = PortError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || PortError::BadIdentity(s.to_string());
        let mut parts = s.splitn(3, ':');
        let vid = parts.next().ok_or_else(bad)?;
        let pid = parts.next().ok_or_else(bad)?;
        let hex = |p: &str| {
            if p.is_empty() || p.len() > 4 {
                return Err(bad());
            }
            u16::from_str_radix(p, 16).map_err(|_| bad())
        };
        let serial = parts.next().map(str::to_string);
        if serial.as_deref() == Some("") {
            return Err(bad());
        }
        Ok(UsbId {
            vid: hex(vid)?,
            pid: hex(pid)?,
            serial,
        })
    }
}

/// One port as `sledge-bench ports` shows it.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct PortEntry {
    pub path: String,
    /// `usb`, `pci`, `bluetooth` or `unknown`.
    pub kind: &'static str,
    pub vid: Option<u16>,
    pub pid: Option<u16>,
    pub serial: Option<String>,
    pub manufacturer: Option<String>,
    pub product: Option<String>,
    /// Its stable names in `/dev/serial/by-id` (udev), which survive a
    /// replug into another socket.
    pub by_id: Vec<String>,
}

impl PortEntry {
    /// The `--device` string that selects exactly this port, if it is USB.
    pub fn identity(&self) -> Option<String> {
        Some(
            UsbId {
                vid: self.vid?,
                pid: self.pid?,
                serial: self.serial.clone(),
            }
            .to_string(),
        )
    }
}

/// Every serial port the OS reports.
pub fn list() -> Result<Vec<PortEntry>, PortError> {
    let ports = serialport::available_ports().map_err(|e| PortError::List(e.to_string()))?;
    Ok(ports
        .into_iter()
        .map(|p| {
            let mut e = PortEntry {
                path: p.port_name,
                kind: "unknown",
                vid: None,
                pid: None,
                serial: None,
                manufacturer: None,
                product: None,
                by_id: Vec::new(),
            };
            e.by_id = by_id_names(std::path::Path::new(BY_ID_DIR), &e.path);
            match p.port_type {
                serialport::SerialPortType::UsbPort(u) => {
                    e.kind = "usb";
                    e.vid = Some(u.vid);
                    e.pid = Some(u.pid);
                    e.serial = u.serial_number;
                    e.manufacturer = u.manufacturer;
                    e.product = u.product;
                }
                serialport::SerialPortType::PciPort => e.kind = "pci",
                serialport::SerialPortType::BluetoothPort => e.kind = "bluetooth",
                serialport::SerialPortType::Unknown => {}
            }
            e
        })
        .collect())
}

/// Where udev puts the stable names of serial ports.
pub const BY_ID_DIR: &str = "/dev/serial/by-id";

/// The names in `dir` (a `/dev/serial/by-id`) that link to `path`.
pub fn by_id_names(dir: &std::path::Path, path: &str) -> Vec<String> {
    let Ok(target) = std::fs::canonicalize(path) else {
        return Vec::new();
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut names: Vec<String> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| std::fs::canonicalize(p).is_ok_and(|t| t == target))
        .map(|p| p.display().to_string())
        .collect();
    names.sort();
    names
}

/// The listed port `path` names (directly, or through a symlink such as a
/// by-id name): its USB identity, for reports.
pub fn entry_of(path: &str, ports: &[PortEntry]) -> Option<PortEntry> {
    let target = std::fs::canonicalize(path).ok()?;
    ports
        .iter()
        .find(|p| std::fs::canonicalize(&p.path).is_ok_and(|t| t == target))
        .cloned()
}

/// Picks the one port matching `id`; refuses to guess between several.
pub fn find_usb(id: &UsbId, ports: &[PortEntry]) -> Result<String, PortError> {
    let hits: Vec<&PortEntry> = ports
        .iter()
        .filter(|p| p.vid == Some(id.vid) && p.pid == Some(id.pid))
        .filter(|p| match &id.serial {
            Some(s) => p.serial.as_deref() == Some(s.as_str()),
            None => true,
        })
        .collect();
    match hits.as_slice() {
        [] => Err(PortError::NotFound(id.to_string())),
        [one] => Ok(one.path.clone()),
        many => Err(PortError::Ambiguous {
            spec: id.to_string(),
            candidates: many.iter().map(|p| p.path.clone()).collect(),
        }),
    }
}

/// The path to open now for `spec` (USB identities are looked up again on
/// every call, so a reconnect follows a re-enumerated adapter).
pub fn resolve(spec: &PortSpec) -> Result<String, PortError> {
    match spec {
        PortSpec::Path(p) => Ok(p.clone()),
        PortSpec::Usb(id) => find_usb(id, &list()?),
        PortSpec::Tcp(addr) => Ok(format!("tcp://{addr}")),
    }
}

/// Plain-text table for `sledge-bench ports`.
pub fn render_table(ports: &[PortEntry]) -> String {
    if ports.is_empty() {
        return "no serial ports found\n".to_string();
    }
    let mut out = String::new();
    for p in ports {
        let id = p.identity().unwrap_or_else(|| "-".into());
        let desc = [p.manufacturer.as_deref(), p.product.as_deref()]
            .into_iter()
            .flatten()
            .collect::<Vec<_>>()
            .join(" ");
        out.push_str(&format!(
            "{:<24} {:<10} {:<28} {}\n",
            p.path, p.kind, id, desc
        ));
        for name in &p.by_id {
            out.push_str(&format!("  by-id: {name}\n"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn usb(path: &str, vid: u16, pid: u16, sn: Option<&str>) -> PortEntry {
        PortEntry {
            path: path.into(),
            kind: "usb",
            vid: Some(vid),
            pid: Some(pid),
            serial: sn.map(str::to_string),
            manufacturer: None,
            product: None,
            by_id: Vec::new(),
        }
    }

    #[test]
    fn tcp_ports_and_refused_rfc2217() {
        assert_eq!(
            PortSpec::parse("tcp://127.0.0.1:4001").unwrap(),
            PortSpec::Tcp("127.0.0.1:4001".into())
        );
        assert_eq!(
            PortSpec::parse("tcp://lab-host:3002").unwrap().to_string(),
            "tcp://lab-host:3002"
        );
        assert_eq!(
            PortSpec::parse("/dev/ttyUSB0").unwrap(),
            PortSpec::Path("/dev/ttyUSB0".into())
        );
        for bad in ["tcp://host", "tcp://:80", "tcp://h:0", "tcp://h:99999"] {
            assert!(
                matches!(PortSpec::parse(bad), Err(PortError::BadAddress(_))),
                "{bad}"
            );
        }
        assert!(matches!(
            PortSpec::parse("rfc2217://h:1"),
            Err(PortError::Rfc2217(_))
        ));
    }

    #[test]
    fn by_id_names_follow_symlinks() {
        let dir = std::env::temp_dir().join(format!("sledge-by-id-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let dev = dir.join("ttyFAKE0");
        std::fs::write(&dev, b"").unwrap();
        let ids = dir.join("by-id");
        std::fs::create_dir_all(&ids).unwrap();
        std::os::unix::fs::symlink(&dev, ids.join("usb-FTDI_FT232R_A1-if00-port0")).unwrap();
        let names = by_id_names(&ids, dev.to_str().unwrap());
        assert_eq!(names.len(), 1, "{names:?}");
        assert!(names[0].ends_with("usb-FTDI_FT232R_A1-if00-port0"));
        assert!(by_id_names(&ids, "/nonexistent").is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn parses_identities() {
        assert_eq!(
            "0403:6001:A1B2".parse::<UsbId>().unwrap(),
            UsbId {
                vid: 0x0403,
                pid: 0x6001,
                serial: Some("A1B2".into())
            }
        );
        assert_eq!("10c4:ea60".parse::<UsbId>().unwrap().serial, None);
        for bad in ["", "0403", "xyz:6001", "0403:6001:", "12345:1"] {
            assert!(bad.parse::<UsbId>().is_err(), "{bad}");
        }
    }

    #[test]
    fn refuses_to_guess_between_two_adapters() {
        let ports = vec![
            usb("/dev/ttyUSB0", 0x0403, 0x6001, Some("A")),
            usb("/dev/ttyUSB1", 0x0403, 0x6001, Some("B")),
            usb("/dev/ttyACM0", 0x2341, 0x0043, None),
        ];
        let any: UsbId = "0403:6001".parse().unwrap();
        match find_usb(&any, &ports) {
            Err(PortError::Ambiguous { candidates, .. }) => assert_eq!(candidates.len(), 2),
            other => panic!("{other:?}"),
        }
        let b: UsbId = "0403:6001:B".parse().unwrap();
        assert_eq!(find_usb(&b, &ports).unwrap(), "/dev/ttyUSB1");
        let none: UsbId = "0403:6001:C".parse().unwrap();
        assert!(matches!(
            find_usb(&none, &ports),
            Err(PortError::NotFound(_))
        ));
    }
}
