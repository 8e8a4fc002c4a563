//! Compile-time fingerprint of everything that shapes the wire.

use postcard_schema::key::hash::fnv1a64::hash_ty_path;

use crate::message::table::kind_description;
use crate::message::{DeviceMessage, Hello, HostMessage};
use crate::PROTOCOL_VERSION;

/// The parts of the wire contract that are not in the Rust types: header
/// layout, CRC, framing and the kind table. Hashed together with the
/// postcard schemas of both directions.
pub const SCHEMA_DESCRIPTION: &str = concat!(
    "sledge-protocol v1; \
     frame=COBS(header|postcard(payload)|crc16le)|0x00; \
     header=version:u8,kind:u8,seq:u16le; crc=CRC-16/IBM-3740; ",
    kind_description!()
);

/// Hash of [`SCHEMA_DESCRIPTION`] and of the postcard schema of every
/// message (FNV-1a 64 as postcard-rpc keys use, folded to 32 bits). It
/// changes when any field, variant or type changes; `Hello` carries it so
/// the host refuses a device built from another schema.
pub const SCHEMA_FINGERPRINT: u32 = {
    let h = u64::from_le_bytes(hash_ty_path::<(DeviceMessage, HostMessage)>(
        SCHEMA_DESCRIPTION,
    ));
    (h ^ (h >> 32)) as u32
};

/// Why the host refuses to talk to a device after its `Hello`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Incompatible {
    #[error("device speaks protocol version {device}, host {host}")]
    Version { device: u8, host: u8 },
    #[error("device schema fingerprint {device:#010x}, host {host:#010x}")]
    Schema { device: u32, host: u32 },
}

impl Hello {
    /// Checks the device's protocol version and schema fingerprint against
    /// this build's; the host calls it on every `Hello`.
    pub const fn check_compatible(&self) -> Result<(), Incompatible> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(Incompatible::Version {
                device: self.protocol_version,
                host: PROTOCOL_VERSION,
            });
        }
        if self.schema_fingerprint != SCHEMA_FINGERPRINT {
            return Err(Incompatible::Schema {
                device: self.schema_fingerprint,
                host: SCHEMA_FINGERPRINT,
            });
        }
        Ok(())
    }
}
