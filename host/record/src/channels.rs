//! The decoded (JSON) channels of a recording, with their schemas: what
//! the writer adds to every file and what the live view advertises.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use mcap::Writer;
use sledge_protocol::{PROTOCOL_VERSION, SCHEMA_FINGERPRINT};

use crate::json::JsonType;
use crate::schemas::{self as sch, RAW_ENCODING};
use crate::{topics, RecordError};

/// One typed JSON channel of the file.
pub(crate) struct Typed<T> {
    pub(crate) id: u16,
    pub(crate) ty: JsonType<T>,
}

/// A JSON channel as advertised (file or live view).
#[derive(Debug, Clone)]
pub struct ChannelSpec {
    /// Channel id in the file.
    pub id: u16,
    pub topic: String,
    pub schema_name: String,
    /// The JSON Schema, serialised.
    pub schema: Vec<u8>,
}

impl<T: serde::Serialize + schemars::JsonSchema> Typed<T> {
    fn add<W: Write + Seek>(
        w: &mut Writer<W>,
        specs: &mut Vec<ChannelSpec>,
        topic: &str,
        schema_name: &str,
    ) -> Result<Self, RecordError> {
        let ty = JsonType::<T>::new(schema_name);
        let schema =
            serde_json::to_vec(&ty.schema).map_err(|e| RecordError::Json(e.to_string()))?;
        let s = w.add_schema(&ty.name, "jsonschema", &schema)?;
        let id = w.add_channel(s, topic, "json", &BTreeMap::new())?;
        specs.push(ChannelSpec {
            id,
            topic: topic.into(),
            schema_name: ty.name.clone(),
            schema,
        });
        Ok(Typed { id, ty })
    }
}

/// The decoded (JSON) channels every recording has, with their schemas.
pub fn json_channel_specs() -> Result<Vec<ChannelSpec>, RecordError> {
    let mut w = Writer::new(std::io::Cursor::new(Vec::new()))?;
    let mut specs = Vec::new();
    Channels::new(&mut w, &mut specs)?;
    Ok(specs)
}

/// The decoded channels. Adding one: a field here, a `Typed::add` line in
/// [`Channels::new`], a message type in `schemas`; the live view serves it
/// too.
pub(crate) struct Channels {
    pub(crate) raw_rx: u16,
    pub(crate) raw_tx: u16,
    pub(crate) telemetry: Typed<sch::TelemetryMsg>,
    pub(crate) state: Typed<sch::StateMsg>,
    pub(crate) events: Typed<sch::LogMsg>,
    pub(crate) link: Typed<sch::LinkMsg>,
    pub(crate) commands: Typed<sch::CommandMsg>,
    pub(crate) envelope: Typed<sch::EnvelopeMsg>,
    pub(crate) steps: Typed<sch::StepMsg>,
    pub(crate) truth: Typed<sch::TruthMsg>,
    pub(crate) burst: Typed<sch::BurstSampleMsg>,
    pub(crate) verdicts: Typed<sch::VerdictMsg>,
}

impl Channels {
    pub(crate) fn new<W: Write + Seek>(
        w: &mut Writer<W>,
        specs: &mut Vec<ChannelSpec>,
    ) -> Result<Self, RecordError> {
        let mut meta = BTreeMap::new();
        meta.insert("protocol_version".into(), PROTOCOL_VERSION.to_string());
        meta.insert(
            "schema_fingerprint".into(),
            format!("{SCHEMA_FINGERPRINT:#010x}"),
        );
        meta.insert(
            "format".into(),
            "exact wire bytes of one frame: COBS(header|postcard|crc16) 0x00".into(),
        );
        meta.insert(
            "publish_time".into(),
            "host wall clock when the frame was received (rx) or sent (tx)".into(),
        );
        Ok(Channels {
            raw_rx: w.add_channel(0, topics::RAW_RX, RAW_ENCODING, &meta)?,
            raw_tx: w.add_channel(0, topics::RAW_TX, RAW_ENCODING, &meta)?,
            telemetry: Typed::add(w, specs, topics::TELEMETRY, "sledge.Telemetry")?,
            state: Typed::add(w, specs, topics::STATE, "sledge.State")?,
            events: Typed::add(w, specs, topics::EVENTS, "foxglove.Log")?,
            link: Typed::add(w, specs, topics::LINK, "sledge.LinkEvent")?,
            commands: Typed::add(w, specs, topics::COMMANDS, "sledge.Command")?,
            envelope: Typed::add(w, specs, topics::ENVELOPE, "sledge.Envelope")?,
            steps: Typed::add(w, specs, topics::STEPS, "sledge.StepOutcome")?,
            truth: Typed::add(w, specs, topics::PLANT_TRUTH, "sledge.PlantTruth")?,
            burst: Typed::add(w, specs, topics::BURST, "sledge.BurstSample")?,
            verdicts: Typed::add(w, specs, topics::VERDICTS, "sledge.Verdict")?,
        })
    }
}
