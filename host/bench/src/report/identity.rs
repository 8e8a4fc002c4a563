//! What was tested: the device (kind, firmware, board id, protocol), the
//! port it was reached on (with its USB identity) and, for simulated
//! devices, the plant. Every report carries it, so CI can tell a virtual
//! pass from a board pass.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use sledge_plant::PlantOverrides;
use sledge_protocol::{DeviceKind, Hello};

/// The device a run was judged on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DeviceIdentity {
    /// `virtual`, `emulated-board` or `board`.
    pub kind: String,
    /// Firmware version, `MAJOR.MINOR.PATCH`.
    pub firmware_version: String,
    /// The firmware's build id (first 32 bits of its git revision), 8 hex
    /// digits; `00000000` when unknown.
    pub firmware_build_id: String,
    /// The board's id (`Hello::device_id`), 8 hex digits.
    pub board_id: String,
    /// Protocol version the device speaks.
    pub protocol_version: u8,
    /// Hash of the message schema, `0x` and 8 hex digits.
    pub schema_fingerprint: String,
    /// Device control period, µs.
    pub control_period_us: u32,
    /// The port as given (`/dev/ttyUSB0`, `tcp://HOST:PORT`, `VID:PID`),
    /// or the built-in device's pseudo-terminal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub port: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baud: Option<u32>,
    /// The USB serial adapter behind the port, when it is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub usb: Option<UsbIdentity>,
    /// The emulated board's MSP430 image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<String>,
    /// Simulated devices: the plant the run was judged on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<PlantSettings>,
}

/// A USB serial adapter.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct UsbIdentity {
    /// `VID:PID[:SERIAL]` (hex), what `--device` takes.
    pub id: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub manufacturer: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub product: Option<String>,
    /// Its `/dev/serial/by-id` names.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub by_id: Vec<String>,
}

/// The simulated plant of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PlantSettings {
    /// Seed of the plant's noise.
    pub seed: Option<u64>,
    /// Simulated seconds per wall second (`max`: as fast as the host
    /// keeps up), for the built-in device.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed: Option<String>,
    /// Parameter variations (`sledge_plant::PlantOverrides` by name);
    /// empty = the base plant.
    #[schemars(with = "std::collections::BTreeMap<String, f64>")]
    pub overrides: PlantOverrides,
}

/// `virtual`, `emulated-board`, `board`.
pub fn kind_name(kind: DeviceKind) -> &'static str {
    match kind {
        DeviceKind::Virtual => "virtual",
        DeviceKind::EmulatedBoard => "emulated-board",
        DeviceKind::Board => "board",
    }
}

impl DeviceIdentity {
    /// What the device's `Hello` says about itself.
    pub fn from_hello(h: &Hello) -> DeviceIdentity {
        let v = h.firmware_version;
        DeviceIdentity {
            kind: kind_name(h.device_kind).into(),
            firmware_version: format!("{}.{}.{}", v.major, v.minor, v.patch),
            firmware_build_id: format!("{:08x}", h.build_id),
            board_id: format!("{:08x}", h.device_id),
            protocol_version: h.protocol_version,
            schema_fingerprint: format!("{:#010x}", h.schema_fingerprint),
            control_period_us: h.control_period_us,
            port: None,
            baud: None,
            usb: None,
            image: None,
            plant: None,
        }
    }

    /// The device as named by the port and what it said (`hello`), if it
    /// said anything.
    pub fn on_port(hello: Option<&Hello>, port: &str, baud: u32) -> Option<DeviceIdentity> {
        let mut d = DeviceIdentity::from_hello(hello?);
        if !port.is_empty() {
            d.port = Some(port.to_string());
            d.baud = (!port.starts_with("tcp://")).then_some(baud);
            d.usb = usb_of(port);
        }
        Some(d)
    }

    /// Whether a plant stood behind the device.
    pub fn is_simulated(&self) -> bool {
        self.kind != "board"
    }

    /// `key = value` pairs for JUnit properties and the table header.
    pub fn properties(&self) -> Vec<(&'static str, String)> {
        let mut p = vec![
            ("device_kind", self.kind.clone()),
            ("firmware_version", self.firmware_version.clone()),
            ("firmware_build_id", self.firmware_build_id.clone()),
            ("board_id", self.board_id.clone()),
            ("protocol_version", self.protocol_version.to_string()),
            ("schema_fingerprint", self.schema_fingerprint.clone()),
            ("control_period_us", self.control_period_us.to_string()),
        ];
        if let Some(port) = &self.port {
            p.push(("port", port.clone()));
        }
        if let Some(b) = self.baud {
            p.push(("baud", b.to_string()));
        }
        if let Some(u) = &self.usb {
            p.push(("usb_id", u.id.clone()));
            let desc = [u.manufacturer.as_deref(), u.product.as_deref()]
                .into_iter()
                .flatten()
                .collect::<Vec<_>>()
                .join(" ");
            if !desc.is_empty() {
                p.push(("usb_product", desc));
            }
            if let Some(b) = u.by_id.first() {
                p.push(("usb_by_id", b.clone()));
            }
        }
        if let Some(i) = &self.image {
            p.push(("firmware_image", i.clone()));
        }
        if let Some(pl) = &self.plant {
            if let Some(s) = pl.seed {
                p.push(("plant_seed", s.to_string()));
            }
            if let Some(s) = &pl.speed {
                p.push(("plant_speed", s.clone()));
            }
            p.push((
                "plant",
                if pl.overrides.is_empty() {
                    "base".to_string()
                } else {
                    pl.overrides.to_string()
                },
            ));
        }
        p
    }

    /// One line for a terminal: `emulated-board, firmware 0.1.0 build
    /// 1a2b3c4d, board 00000001, protocol 3 (0x...), port ...`.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "{}, firmware {} build {}, board {}, protocol {} ({})",
            self.kind,
            self.firmware_version,
            self.firmware_build_id,
            self.board_id,
            self.protocol_version,
            self.schema_fingerprint
        );
        if let Some(p) = &self.port {
            s.push_str(&format!(", port {p}"));
            if let Some(b) = self.baud {
                s.push_str(&format!(" at {b} baud"));
            }
        }
        if let Some(u) = &self.usb {
            s.push_str(&format!(", USB {}", u.id));
        }
        if let Some(i) = &self.image {
            s.push_str(&format!(", image {i}"));
        }
        if let Some(pl) = &self.plant {
            s.push_str(", plant ");
            if pl.overrides.is_empty() {
                s.push_str("base");
            } else {
                s.push_str(&pl.overrides.to_string());
            }
            if let Some(seed) = pl.seed {
                s.push_str(&format!(" seed {seed}"));
            }
        }
        s
    }
}

/// The USB adapter behind `port`, if the OS lists one there.
pub fn usb_of(port: &str) -> Option<UsbIdentity> {
    if port.starts_with("tcp://") {
        return None;
    }
    let list = sledge_link::ports::list().ok()?;
    let e = match port.parse::<sledge_link::ports::UsbId>() {
        Ok(id) => {
            let path = sledge_link::ports::find_usb(&id, &list).ok()?;
            list.into_iter().find(|p| p.path == path)?
        }
        Err(_) => sledge_link::ports::entry_of(port, &list)?,
    };
    Some(UsbIdentity {
        id: e.identity()?,
        manufacturer: e.manufacturer,
        product: e.product,
        by_id: e.by_id,
    })
}

/// `key = value` pairs shared by every run, values that differ joined as
/// `a, b` in first-seen order (JUnit has properties per suite only).
pub fn merged_properties(devices: &[&DeviceIdentity]) -> Vec<(String, String)> {
    let mut out: Vec<(String, Vec<String>)> = Vec::new();
    for d in devices {
        for (k, v) in d.properties() {
            match out.iter_mut().find(|(key, _)| key == k) {
                Some((_, vals)) => {
                    if !vals.contains(&v) {
                        vals.push(v);
                    }
                }
                None => out.push((k.to_string(), vec![v])),
            }
        }
    }
    out.into_iter().map(|(k, v)| (k, v.join(", "))).collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub fn emulated() -> DeviceIdentity {
        DeviceIdentity {
            kind: "emulated-board".into(),
            firmware_version: "0.1.0".into(),
            firmware_build_id: "1a2b3c4d".into(),
            board_id: "000000f1".into(),
            protocol_version: 3,
            schema_fingerprint: "0x12345678".into(),
            control_period_us: 4000,
            port: Some("/tmp/x/virtual-tty".into()),
            baud: Some(115_200),
            usb: None,
            image: Some("/fw/sledge-firmware".into()),
            plant: Some(PlantSettings {
                seed: Some(7),
                speed: Some("max".into()),
                overrides: PlantOverrides::default(),
            }),
        }
    }

    #[test]
    fn properties_name_kind_build_board_port_and_plant() {
        let d = emulated();
        let p = d.properties();
        let get = |k: &str| p.iter().find(|(key, _)| *key == k).map(|(_, v)| v.clone());
        assert_eq!(get("device_kind").as_deref(), Some("emulated-board"));
        assert_eq!(get("firmware_build_id").as_deref(), Some("1a2b3c4d"));
        assert_eq!(get("board_id").as_deref(), Some("000000f1"));
        assert_eq!(get("plant_seed").as_deref(), Some("7"));
        assert_eq!(get("plant").as_deref(), Some("base"));
        assert_eq!(get("usb_id"), None);
        let s = d.summary();
        assert!(
            s.starts_with("emulated-board, firmware 0.1.0 build 1a2b3c4d"),
            "{s}"
        );
        let mut other = emulated();
        other.plant.as_mut().unwrap().seed = Some(8);
        let m = merged_properties(&[&d, &other, &d]);
        let seed = m.iter().find(|(k, _)| k == "plant_seed").unwrap();
        assert_eq!(seed.1, "7, 8");
        let kind = m.iter().find(|(k, _)| k == "device_kind").unwrap();
        assert_eq!(kind.1, "emulated-board");
    }

    #[test]
    fn from_hello_is_what_the_device_said() {
        let h = Hello {
            protocol_version: 2,
            schema_fingerprint: 0xdead_beef,
            firmware_version: sledge_protocol::FirmwareVersion {
                major: 1,
                minor: 2,
                patch: 3,
            },
            build_id: 0xabc,
            device_id: 0x42,
            device_kind: DeviceKind::Board,
            control_period_us: 4000,
            telemetry_rate_hz: 250,
            mode_request: sledge_protocol::ModeRequest::Slow,
            controller: sledge_core::presets::PI_ANTI_WINDUP,
            slot_pitch_um: 1,
            watchdog_ms: 0,
        };
        let d = DeviceIdentity::on_port(Some(&h), "tcp://10.0.0.2:4001", 115_200).unwrap();
        assert_eq!(d.kind, "board");
        assert_eq!(d.firmware_version, "1.2.3");
        assert_eq!(d.firmware_build_id, "00000abc");
        assert_eq!(d.board_id, "00000042");
        assert_eq!(d.schema_fingerprint, "0xdeadbeef");
        assert_eq!(d.baud, None);
        assert!(!d.is_simulated());
        assert!(DeviceIdentity::on_port(None, "x", 1).is_none());
    }
}
