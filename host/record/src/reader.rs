//! Reading recordings, complete or cut short, and rewriting a cut one as a
//! complete indexed file.

use std::collections::{BTreeMap, HashMap};
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata, Record};
use mcap::Attachment;

use super::{meta, topics, RecordError};

/// One raw frame as recorded.
#[derive(Debug, Clone)]
pub struct RawMsg {
    /// Host receive (or send) time, ns since the Unix epoch.
    pub log_time: u64,
    pub publish_time: u64,
    pub sequence: u32,
    pub data: Vec<u8>,
}

/// What replay needs from a recording.
#[derive(Debug, Default)]
pub struct Recording {
    pub path: PathBuf,
    pub rx: Vec<RawMsg>,
    pub tx: Vec<RawMsg>,
    /// `/steps` messages (JSON), in order.
    pub steps: Vec<Vec<u8>>,
    /// `/link` events, each where it happened among the raw frames.
    pub link: Vec<LinkMark>,
    /// Metadata records by name (a later record with the same name wins).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// (name, media type, bytes)
    pub attachments: Vec<(String, String, Vec<u8>)>,
    /// The file has its summary and end magic.
    pub complete: bool,
    /// Why reading stopped early, for a file cut short.
    pub truncated: Option<String>,
}

/// A `/link` message (JSON) and how many `/raw/rx` and `/raw/tx` messages
/// came before it in the file (the order the link task saw them in).
#[derive(Debug, Clone, Default)]
pub struct LinkMark {
    pub rx_before: usize,
    pub tx_before: usize,
    pub data: Vec<u8>,
}

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Largest top-level record read into memory (a chunk is about a second).
const MAX_RECORD: u64 = 256 << 20;

/// Opens a recording for streaming: a regular file (a FIFO or a device
/// such as /dev/zero is refused before it is opened) with the MCAP magic.
fn open_regular(path: &Path) -> Result<(std::fs::File, u64), RecordError> {
    let m = std::fs::metadata(path).map_err(|e| RecordError::io(path, e))?;
    if !m.is_file() {
        return Err(RecordError::NotMcap {
            path: path.to_path_buf(),
            why: "not a regular file (a FIFO, device or directory)".into(),
        });
    }
    let mut f = std::fs::File::open(path).map_err(|e| RecordError::io(path, e))?;
    let mut magic = [0u8; 8];
    if f.read_exact(&mut magic).is_err() || magic != MAGIC {
        return Err(RecordError::NotMcap {
            path: path.to_path_buf(),
            why: "missing MCAP magic".into(),
        });
    }
    Ok((f, m.len()))
}

/// What a walk over a file found.
#[derive(Debug, Default)]
struct Walked {
    /// Summary, footer and end magic read, nothing damaged.
    complete: bool,
    /// Damaged or cut records, in file order.
    damage: Vec<String>,
    /// Reads the damage scans made (a count, for the tests: the scan of
    /// 50 MB of zeros is a few dozen block reads, not one read per byte).
    #[cfg_attr(not(test), allow(dead_code))]
    scan_reads: u64,
}

/// Asked to stop (Ctrl-C of `recover`).
#[derive(Debug, Default)]
pub struct Stop(std::sync::atomic::AtomicBool);

impl Stop {
    pub fn set(&self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed);
    }
    pub fn is_set(&self) -> bool {
        self.0.load(std::sync::atomic::Ordering::Relaxed)
    }
}

fn known_opcode(op: u8) -> bool {
    (mcap::records::op::HEADER..=mcap::records::op::DATA_END).contains(&op)
}

/// Block the damage scan reads at a time.
const SCAN_BLOCK: usize = 1 << 20;

/// Most bytes of data (holes of a sparse file are skipped for free) one
/// damaged region is scanned for an intact chunk before the walk gives up
/// (R14: the work is bounded whatever the file's size). The bench's chunks
/// are about a second or 1 MiB, so a real recording resyncs within one.
const MAX_SCAN: u64 = 1 << 30;

/// Bytes of a chunk record's start that [`chunk_header_plausible`] needs:
/// opcode, length, start and end time, uncompressed size, crc, the
/// compression's length, at most 4 bytes of it, the records' length.
const CHUNK_HEAD: usize = 1 + 8 + 8 + 8 + 8 + 4 + 4 + 4 + 8;

/// The start of a chunk record at `at` (its first bytes in `h`) looks
/// right: its header fields add up to the record's length and name a known
/// compression. Cheap, so a `0x06` byte in damage costs next to nothing.
fn chunk_header_plausible(h: &[u8], at: u64, size: u64) -> bool {
    const FIXED: usize = CHUNK_HEAD - 4 - 8;
    if h.len() < FIXED + 8 {
        return false;
    }
    let u64_at = |i: usize| u64::from_le_bytes(h[i..i + 8].try_into().unwrap_or([0; 8]));
    let len = u64_at(1);
    let (start, end) = (u64_at(9), u64_at(17));
    let clen = u32::from_le_bytes(h[37..41].try_into().unwrap_or([0; 4])) as usize;
    if len > MAX_RECORD || len > size.saturating_sub(at + 9) || start > end || clen > 4 {
        return false;
    }
    if h.len() < FIXED + clen + 8 {
        return false;
    }
    if !matches!(&h[FIXED..FIXED + clen], b"" | b"zstd" | b"lz4") {
        return false;
    }
    let records_len = u64_at(FIXED + clen);
    records_len.checked_add((FIXED - 9 + clen + 8) as u64) == Some(len)
}

/// Where, at or after `from`, the next byte that may start an intact
/// chunk is: holes are skipped with `SEEK_DATA`, data is searched a block
/// at a time for the chunk opcode (memchr), and a candidate must have a
/// plausible chunk header. `None` if there is none before `size`, or the
/// scan gave up after [`MAX_SCAN`] bytes of data (reported in `out`).
fn next_chunk(
    f: &std::fs::File,
    mut from: u64,
    size: u64,
    out: &mut Walked,
    stop: &Stop,
) -> Option<u64> {
    use std::os::fd::AsRawFd;
    let begin = from;
    let mut scanned = 0u64;
    let mut block = vec![0u8; SCAN_BLOCK];
    while from < size {
        if stop.is_set() {
            return None;
        }
        // A hole reads as zeros and holds no record: jump to the next data.
        match nix::unistd::lseek(
            f.as_raw_fd(),
            i64::try_from(from).unwrap_or(i64::MAX),
            nix::unistd::Whence::SeekData,
        ) {
            Ok(d) => from = from.max(u64::try_from(d).unwrap_or(from)),
            // Nothing but a hole up to the end.
            Err(nix::errno::Errno::ENXIO) => return None,
            // SEEK_DATA not supported here: scan everything.
            Err(_) => {}
        }
        if from >= size {
            return None;
        }
        if scanned >= MAX_SCAN {
            out.damage.push(format!(
                "no intact chunk in {} MiB of damage after byte {begin}; stopped scanning at byte {from}",
                scanned >> 20
            ));
            return None;
        }
        let n = (size - from).min(SCAN_BLOCK as u64) as usize;
        out.scan_reads += 1;
        let got = match read_some_at(f, from, &mut block[..n]) {
            Ok(0) | Err(_) => return None,
            Ok(got) => got,
        };
        let mut i = 0;
        while let Some(j) = memchr::memchr(mcap::records::op::CHUNK, &block[i..got]) {
            let at = from + (i + j) as u64;
            let k = i + j;
            let plausible = if got - k >= CHUNK_HEAD || from + got as u64 >= size {
                chunk_header_plausible(&block[k..got.min(k + CHUNK_HEAD)], at, size)
            } else {
                // The header runs past this block: read it on its own.
                let mut h = [0u8; CHUNK_HEAD];
                let n = (size - at).min(CHUNK_HEAD as u64) as usize;
                read_at(f, at, &mut h[..n]).is_ok() && chunk_header_plausible(&h[..n], at, size)
            };
            if plausible {
                return Some(at);
            }
            i += j + 1;
        }
        from += got as u64;
        scanned += got as u64;
    }
    None
}

/// Streams the top-level records of `f` (after the magic) and hands every
/// record inside them (chunks decompressed, their CRC checked first) to
/// `visit`. A damaged record is reported and skipped; if its length field
/// is what was damaged, the walk resyncs at the next chunk that reads
/// back intact, found by [`next_chunk`] (fast on zeros, holes and junk).
/// Memory: one top-level record at a time.
fn walk(
    f: &mut std::fs::File,
    size: u64,
    stop: &Stop,
    mut visit: impl FnMut(u8, &[u8]),
) -> Result<Walked, RecordError> {
    use mcap::records::op;
    let mut out = Walked::default();
    let mut offset = MAGIC.len() as u64;
    let mut data_end = false;
    let mut footer = false;
    let mut resyncing = false;
    while offset < size {
        if stop.is_set() {
            return Err(RecordError::Interrupted);
        }
        let left = size - offset;
        let mut head = [0u8; 9];
        if left < 9 || read_at(f, offset, &mut head).is_err() {
            if footer && left == MAGIC.len() as u64 {
                let mut m = [0u8; 8];
                if read_at(f, offset, &mut m).is_ok() && m == MAGIC {
                    out.complete = data_end && out.damage.is_empty();
                    return Ok(out);
                }
            }
            out.damage
                .push(format!("file ends inside a record at byte {offset}"));
            break;
        }
        let opcode = head[0];
        let len = u64::from_le_bytes(head[1..9].try_into().unwrap_or([0; 8]));
        if !resyncing && known_opcode(opcode) && len <= MAX_RECORD && len > left - 9 {
            out.damage
                .push(format!("file ends inside a record at byte {offset}"));
            break;
        }
        // While resyncing only a chunk (its CRC checked) is trusted.
        let plausible = known_opcode(opcode)
            && (!resyncing || opcode == op::CHUNK)
            && len <= left - 9
            && len <= MAX_RECORD;
        let ok = plausible && {
            let mut rec = vec![0u8; 9 + len as usize];
            read_at(f, offset, &mut rec).is_ok() && {
                match inner_records(&rec) {
                    Ok(records) => {
                        if !data_end {
                            for (o, d) in &records {
                                visit(*o, d);
                            }
                        }
                        true
                    }
                    Err(e) => {
                        if !resyncing {
                            out.damage.push(format!("record at byte {offset}: {e}"));
                        }
                        // The length was plausible: skip just this record.
                        !resyncing
                    }
                }
            }
        };
        if ok {
            if resyncing {
                out.damage.push(format!("resynced at byte {offset}"));
                resyncing = false;
            }
            match opcode {
                op::DATA_END => data_end = true,
                op::FOOTER => footer = true,
                _ => {}
            }
            offset += 9 + len;
        } else {
            if !resyncing {
                out.damage
                    .push(format!("damaged record header at byte {offset}"));
                resyncing = true;
            }
            match next_chunk(f, offset + 1, size, &mut out, stop) {
                Some(at) => offset = at,
                None => {
                    if stop.is_set() {
                        return Err(RecordError::Interrupted);
                    }
                    break;
                }
            }
        }
    }
    Ok(out)
}

fn read_at(f: &std::fs::File, offset: u64, buf: &mut [u8]) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(f, buf, offset)
}

/// One `pread`, retried on EINTR: may return fewer bytes than asked.
fn read_some_at(f: &std::fs::File, offset: u64, buf: &mut [u8]) -> std::io::Result<usize> {
    loop {
        match std::os::unix::fs::FileExt::read_at(f, buf, offset) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            r => return r,
        }
    }
}

/// The records in one top-level record (the inner ones of a chunk).
fn inner_records(rec: &[u8]) -> Result<Vec<(u8, Vec<u8>)>, String> {
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(rec.len().max(1 << 20) * 64),
    );
    let mut rest = rec;
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| e.to_string())? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(rest.len());
                if n == 0 {
                    break;
                }
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { data, opcode } => out.push((opcode, data.to_vec())),
        }
    }
    if !rest.is_empty() {
        return Err("record not fully read".into());
    }
    Ok(out)
}

/// Which recorded channel a message belongs to, for replay.
#[derive(Clone, Copy)]
enum Wanted {
    Rx,
    Tx,
    Steps,
    Link,
}

/// The damage-scan reads a walk over `path` makes (tests of R14).
#[cfg(test)]
pub(crate) fn scan_reads(path: &Path) -> (u64, Vec<String>) {
    let (mut f, size) = open_regular(path).unwrap();
    let w = walk(&mut f, size, &Stop::default(), |_, _| {}).unwrap();
    (w.scan_reads, w.damage)
}

impl Recording {
    /// Reads the raw channels and the metadata, streaming the file. A
    /// file without its summary is read up to its end; damaged chunks are
    /// skipped (reported in `truncated`).
    pub fn open(path: &Path) -> Result<Recording, RecordError> {
        use mcap::records::op;
        let (mut f, size) = open_regular(path)?;
        let mut rec = Recording {
            path: path.to_path_buf(),
            ..Recording::default()
        };
        let mut wanted: HashMap<u16, Wanted> = HashMap::new();
        let walked = walk(
            &mut f,
            size,
            &Stop::default(),
            |opcode, data| match opcode {
                op::CHANNEL => {
                    if let Ok(Record::Channel(c)) = mcap::parse_record(opcode, data) {
                        let w = match c.topic.as_str() {
                            topics::RAW_RX => Some(Wanted::Rx),
                            topics::RAW_TX => Some(Wanted::Tx),
                            topics::STEPS => Some(Wanted::Steps),
                            topics::LINK => Some(Wanted::Link),
                            _ => None,
                        };
                        if let Some(w) = w {
                            wanted.insert(c.id, w);
                        }
                    }
                }
                op::MESSAGE => {
                    // channel_id: u16 LE is the first field; look before parsing.
                    let Some(id) = data.get(..2).map(|b| u16::from_le_bytes([b[0], b[1]])) else {
                        return;
                    };
                    let Some(w) = wanted.get(&id).copied() else {
                        return;
                    };
                    if let Ok(Record::Message { header, data }) = mcap::parse_record(opcode, data) {
                        let raw = RawMsg {
                            log_time: header.log_time,
                            publish_time: header.publish_time,
                            sequence: header.sequence,
                            data: data.into_owned(),
                        };
                        match w {
                            Wanted::Rx => rec.rx.push(raw),
                            Wanted::Tx => rec.tx.push(raw),
                            Wanted::Steps => rec.steps.push(raw.data),
                            Wanted::Link => rec.link.push(LinkMark {
                                rx_before: rec.rx.len(),
                                tx_before: rec.tx.len(),
                                data: raw.data,
                            }),
                        }
                    }
                }
                op::METADATA => {
                    if let Ok(Record::Metadata(Metadata { name, metadata })) =
                        mcap::parse_record(opcode, data)
                    {
                        rec.metadata.insert(name, metadata);
                    }
                }
                op::ATTACHMENT => {
                    if let Ok(Record::Attachment { header, data, .. }) =
                        mcap::parse_record(opcode, data)
                    {
                        rec.attachments
                            .push((header.name, header.media_type, data.into_owned()));
                    }
                }
                _ => {}
            },
        )?;
        rec.complete = walked.complete;
        if !walked.complete {
            rec.truncated = Some(if walked.damage.is_empty() {
                "no summary (file cut short)".into()
            } else {
                walked.damage.join("; ")
            });
        }
        Ok(rec)
    }

    /// The `run` record, which replay needs.
    pub fn run_record(&self) -> Result<&BTreeMap<String, String>, RecordError> {
        self.metadata
            .get(meta::RUN)
            .ok_or_else(|| RecordError::NoRunRecord {
                path: self.path.clone(),
            })
    }
}

/// What `recover` did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecoverReport {
    pub source: PathBuf,
    pub output: PathBuf,
    pub messages: u64,
    pub metadata: usize,
    pub attachments: usize,
    pub source_was_complete: bool,
    /// Why the source ended early.
    pub cut: Option<String>,
}

/// Rewrites what is readable in `src` as a complete indexed MCAP at `out`
/// (streaming; damaged chunks are skipped). Fails if nothing is readable.
pub fn recover(src: &Path, out: &Path) -> Result<RecoverReport, RecordError> {
    recover_until(src, out, &Stop::default())
}

/// [`recover`] that gives up when `stop` is set (Ctrl-C): the partial
/// `.mcap.part` is removed on every error, an interruption included, so
/// only a SIGKILL can leave one behind.
pub fn recover_until(src: &Path, out: &Path, stop: &Stop) -> Result<RecoverReport, RecordError> {
    let (mut f, size) = open_regular(src)?;
    let tmp = out.with_extension("mcap.part");
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(|e| RecordError::io(&tmp, e))?;
    let result = (|| {
        let mut w = super::write_options().create(BufWriter::new(file))?;
        let mut schemas: HashMap<u16, (String, String, Vec<u8>)> = HashMap::new();
        let mut channels: HashMap<u16, mcap::records::Channel> = HashMap::new();
        let mut channel_map: HashMap<u16, u16> = HashMap::new();
        let mut schema_map: HashMap<u16, u16> = HashMap::new();
        let mut metadata: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
        let mut attachments: Vec<(String, String, Vec<u8>)> = Vec::new();
        let mut messages = 0u64;
        let mut write_error: Option<RecordError> = None;
        let walked = walk(&mut f, size, stop, |opcode, data| {
            if write_error.is_some() {
                return;
            }
            let r = (|| -> Result<(), RecordError> {
                match mcap::parse_record(opcode, data) {
                    Ok(Record::Schema { header, data }) => {
                        schemas
                            .insert(header.id, (header.name, header.encoding, data.into_owned()));
                    }
                    Ok(Record::Channel(c)) => {
                        channels.insert(c.id, c);
                    }
                    Ok(Record::Message { header, data }) => {
                        let Some(ch) = channels.get(&header.channel_id) else {
                            return Ok(()); // its channel was in a damaged chunk
                        };
                        let new_id = match channel_map.get(&ch.id) {
                            Some(id) => *id,
                            None => {
                                let schema_id = match schemas.get(&ch.schema_id) {
                                    None => 0,
                                    Some((name, enc, d)) => match schema_map.get(&ch.schema_id) {
                                        Some(id) => *id,
                                        None => {
                                            let id = w.add_schema(name, enc, d)?;
                                            schema_map.insert(ch.schema_id, id);
                                            id
                                        }
                                    },
                                };
                                let id = w.add_channel(
                                    schema_id,
                                    &ch.topic,
                                    &ch.message_encoding,
                                    &ch.metadata,
                                )?;
                                channel_map.insert(ch.id, id);
                                id
                            }
                        };
                        w.write_to_known_channel(
                            &MessageHeader {
                                channel_id: new_id,
                                sequence: header.sequence,
                                log_time: header.log_time,
                                publish_time: header.publish_time,
                            },
                            &data,
                        )?;
                        messages += 1;
                    }
                    Ok(Record::Metadata(Metadata { name, metadata: m })) => {
                        metadata.insert(name, m);
                    }
                    Ok(Record::Attachment { header, data, .. }) => {
                        attachments.push((header.name, header.media_type, data.into_owned()));
                    }
                    _ => {}
                }
                Ok(())
            })();
            if let Err(e) = r {
                write_error = Some(e);
            }
        })?;
        if let Some(e) = write_error {
            return Err(e);
        }
        if messages == 0 && metadata.is_empty() && attachments.is_empty() {
            return Err(RecordError::NotMcap {
                path: src.to_path_buf(),
                why: format!(
                    "nothing to recover (no intact message{})",
                    if walked.damage.is_empty() {
                        String::new()
                    } else {
                        format!("; {}", walked.damage.join("; "))
                    }
                ),
            });
        }
        let cut = (!walked.complete).then(|| {
            if walked.damage.is_empty() {
                "no summary (file cut short)".to_string()
            } else {
                walked.damage.join("; ")
            }
        });
        for (name, m) in &metadata {
            w.write_metadata(&Metadata {
                name: name.clone(),
                metadata: m.clone(),
            })?;
        }
        let mut note = BTreeMap::new();
        note.insert("source".into(), src.display().to_string());
        note.insert("messages".into(), messages.to_string());
        note.insert("source_complete".into(), walked.complete.to_string());
        note.insert("cut".into(), cut.clone().unwrap_or_default());
        w.write_metadata(&Metadata {
            name: "recovered".into(),
            metadata: note,
        })?;
        for (name, media_type, data) in &attachments {
            w.attach(&Attachment {
                log_time: 0,
                create_time: 0,
                name: name.clone(),
                media_type: media_type.clone(),
                data: std::borrow::Cow::Borrowed(data),
            })?;
        }
        w.finish()?;
        let mut inner = w.into_inner();
        std::io::Write::flush(&mut inner).map_err(|e| RecordError::io(&tmp, e))?;
        Ok(RecoverReport {
            source: src.to_path_buf(),
            output: out.to_path_buf(),
            messages,
            metadata: metadata.len(),
            attachments: attachments.len(),
            source_was_complete: walked.complete,
            cut,
        })
    })();
    match result {
        Ok(r) => match std::fs::rename(&tmp, out) {
            Ok(()) => Ok(r),
            Err(e) => {
                std::fs::remove_file(&tmp).ok();
                Err(RecordError::io(out, e))
            }
        },
        Err(e) => {
            std::fs::remove_file(&tmp).ok();
            Err(e)
        }
    }
}
