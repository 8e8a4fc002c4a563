//! The message table: every message of both directions declared once, with
//! its header `kind`. From it come the two enums, the `kind` constants,
//! the [`Message`] encode/decode matches, [`MAX_PAYLOAD_LEN`] and the kind
//! part of [`SCHEMA_DESCRIPTION`] (so the schema fingerprint covers the kind
//! numbers), in the spirit of postcard-rpc's `endpoints!`/`topics!`.
//! Device→host kinds live below 0x40, host→device kinds from 0x40, so a
//! frame sent the wrong way is an [`FrameError::UnknownKind`], never a
//! mis-decode.
//!
//! [`Message`]: crate::wire::Message
//! [`FrameError::UnknownKind`]: crate::wire::FrameError::UnknownKind
//! [`SCHEMA_DESCRIPTION`]: crate::schema::SCHEMA_DESCRIPTION

/// Generates one direction's enum and its [`crate::wire::Message`] impl.
macro_rules! direction {
    (
        $(#[$meta:meta])*
        $name:ident { $($kind:literal $const:ident $variant:ident($ty:ty)),+ $(,)? }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, postcard_schema::Schema)]
        pub enum $name {
            $($variant($ty),)+
        }

        impl $crate::wire::Message for $name {
            fn kind(&self) -> u8 {
                match self {
                    $($name::$variant(_) => kind_table::$const,)+
                }
            }

            fn is_known_kind(k: u8) -> bool {
                matches!(k, $(kind_table::$const)|+)
            }

            fn serialize_payload(&self, out: &mut [u8]) -> Result<usize, $crate::wire::FrameError> {
                match self {
                    $($name::$variant(m) => $crate::wire::ser(m, out),)+
                }
            }

            fn payload_len(&self) -> usize {
                match self {
                    $($name::$variant(m) => ser_len(m),)+
                }
            }

            fn deserialize_payload(
                h: &$crate::wire::Header,
                payload: &[u8],
            ) -> Result<Self, $crate::wire::FrameError> {
                match h.kind {
                    $(kind_table::$const => {
                        $crate::wire::de(h, payload).map($name::$variant)
                    })+
                    _ => Err($crate::wire::unknown(h)),
                }
            }
        }
    };
}

/// The whole table: both directions, the kind constants, the largest
/// payload and the kind description.
macro_rules! wire_table {
    (
        $(#[$dmeta:meta])*
        device $dev:ident { $($dk:literal $dc:ident $dv:ident($dt:ty)),+ $(,)? }
        $(#[$hmeta:meta])*
        host $host:ident { $($hk:literal $hc:ident $hv:ident($ht:ty)),+ $(,)? }
    ) => {
        direction! { $(#[$dmeta])* $dev { $($dk $dc $dv($dt)),+ } }
        direction! { $(#[$hmeta])* $host { $($hk $hc $hv($ht)),+ } }

        /// `kind` byte of the header for every message variant (from the
        /// message table in `table.rs`).
        pub mod kind_table {
            $(pub const $dc: u8 = $dk;)+
            $(pub const $hc: u8 = $hk;)+
        }

        /// Largest postcard payload of any message, from the types themselves.
        pub const MAX_PAYLOAD_LEN: usize = {
            use postcard::experimental::max_size::MaxSize;
            let mut m = 0;
            $(if <$dt>::POSTCARD_MAX_SIZE > m { m = <$dt>::POSTCARD_MAX_SIZE; })+
            $(if <$ht>::POSTCARD_MAX_SIZE > m { m = <$ht>::POSTCARD_MAX_SIZE; })+
            m
        };

        /// Largest postcard payload of a host → device message: what the
        /// firmware's receive buffer must hold.
        pub const MAX_HOST_PAYLOAD_LEN: usize = {
            use postcard::experimental::max_size::MaxSize;
            let mut m = 0;
            $(if <$ht>::POSTCARD_MAX_SIZE > m { m = <$ht>::POSTCARD_MAX_SIZE; })+
            m
        };

        /// The kind part of the schema description: `device: Hello=0x01 …;
        /// host: Command=0x40 …`.
        macro_rules! kind_description {
            () => {
                concat!(
                    "device:", $(" ", stringify!($dv), "=", stringify!($dk),)+
                    "; host:", $(" ", stringify!($hv), "=", stringify!($hk),)+
                )
            };
        }
    };
}

use serde::Serialize;

use super::{Ack, Burst, Command, Event, Hello, Nack, PlantTruth, SimCommand, Telemetry};

/// A payload's postcard length, for [`crate::wire::Message::payload_len`].
pub(crate) fn ser_len<T: Serialize + 'static>(value: &T) -> usize {
    // Telemetry, 250 frames a second, is counted from its fields: postcard's
    // size pass went through serde field by field (a twentieth of a sweep
    // run's CPU time). `Any` resolves at compile time per type.
    if let Some(t) = (value as &dyn core::any::Any).downcast_ref::<Telemetry>() {
        return t.payload_len();
    }
    // The size flavour cannot fail: it only counts.
    postcard::experimental::serialized_size(value).unwrap_or(0)
}

wire_table! {
    /// Device → host.
    device DeviceMessage {
        0x01 HELLO Hello(Hello),
        0x02 TELEMETRY Telemetry(Telemetry),
        0x03 EVENT Event(Event),
        0x04 ACK Ack(Ack),
        0x05 NACK Nack(Nack),
        0x06 TRUTH Truth(PlantTruth),
        0x07 BURST Burst(Burst),
    }
    /// Host → device.
    host HostMessage {
        0x40 COMMAND Command(Command),
        0x41 SIM Sim(SimCommand),
    }
}

// A path to the macro for `schema.rs` (clippy does not see that a
// `macro_rules!` needs this re-export to be named by path).
#[allow(clippy::single_component_path_imports)]
pub(crate) use kind_description;
