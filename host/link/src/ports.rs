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
}

impl fmt::Display for PortSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PortSpec::Path(p) => f.write_str(p),
            PortSpec::Usb(id) => write!(f, "{id}"),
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
            };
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
        }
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
