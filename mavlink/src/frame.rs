//! MAVLink framing of link bytes, both ways: the one frame scanner and checksum of the crate,
//! used by the bridge's input filter ([`crate::hil::LinkDecoder`]) and by the ground-station
//! endpoint's reader ([`FrameReader`], `igc-gcs`); and the frames written ([`encode`],
//! [`command_ack_frame`], [`write_checksum`], which [`crate::signing`] signs with).
//!
//! - UDP ([`Framing::Datagrams`]): each datagram is parsed on its own. A frame never spans
//!   datagrams: the bytes of a frame a datagram leaves unfinished are counted and dropped, so
//!   one sender's datagram can never complete another sender's frame, nor lend it a signature.
//! - TCP and serial ([`Framing::Stream`]): one byte stream per link, one buffer. An unfinished
//!   frame waits for the next bytes, unless a complete valid frame after it shows that it never
//!   will (it was cut): then its bytes are dropped at once.
//!
//! A frame is cut with its signature (the 13 bytes after the checksum when the incompatibility
//! flag says signed): [`crate::signing`] checks the frame's own bytes. Bytes that cannot start a
//! frame are dropped at once, so a stream's buffer holds less than one frame between pushes.

use mav::MavMessage;
use mavlink::dialects::common as mav;
use mavlink::{MavHeader, MavlinkVersion, Message};
use serde::Serialize;

/// The first byte of a MAVLink 1 frame.
pub const STX_V1: u8 = 0xFE;
/// The first byte of a MAVLink 2 frame.
pub const STX_V2: u8 = 0xFD;
/// MAVLink 2 incompatibility flag: the frame is signed.
pub const IFLAG_SIGNED: u8 = 0x01;
/// The header of a MAVLink 2 frame, bytes (marker, length, flags, sequence, system, component,
/// message id): the payload follows, then the checksum.
pub const HEADER_LEN_V2: usize = 10;
/// The signature block of a signed MAVLink 2 frame, bytes (after the checksum).
pub const SIGNATURE_LEN: usize = 13;

/// How a link delivers its bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framing {
    /// UDP: datagrams, each parsed on its own.
    Datagrams,
    /// TCP, serial: one byte stream.
    Stream,
}

/// One piece of scanned bytes, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Piece<'a> {
    /// A frame with a good checksum of a message id the dialect knows (MAVLink 1 or 2; a
    /// signed one with its signature).
    Frame(&'a [u8]),
    /// Bytes that cannot start a frame.
    Noise(usize),
    /// A frame candidate that is not a frame (bad checksum, unknown id or flags, or cut short:
    /// a valid frame starts inside it): its bytes.
    Broken(usize),
    /// The bytes of a frame its datagram left unfinished (datagrams only): dropped.
    Unfinished(usize),
}

enum Candidate {
    NeedMore,
    Bad,
    /// A complete frame with a good checksum, this many bytes long.
    Frame(usize),
}

fn extra_crc(id: u32) -> Option<u8> {
    MavMessage::default_message_from_id(id).map(|_| MavMessage::extra_crc(id))
}

fn is_marker(b: u8) -> bool {
    b == STX_V1 || b == STX_V2
}

/// Classifies the bytes at a start-of-frame marker.
fn candidate(b: &[u8]) -> Candidate {
    let v2 = match b.first() {
        Some(&STX_V2) => true,
        Some(&STX_V1) => false,
        _ => return Candidate::Bad,
    };
    if b.len() < 3 {
        return Candidate::NeedMore;
    }
    if v2 && b[2] & !IFLAG_SIGNED != 0 {
        return Candidate::Bad; // unknown incompatibility flags
    }
    let header_len = if v2 { HEADER_LEN_V2 } else { 6 };
    let n = b[1] as usize;
    let signed = v2 && b[2] & IFLAG_SIGNED != 0;
    let total = header_len + n + 2 + if signed { SIGNATURE_LEN } else { 0 };
    if b.len() < total {
        return Candidate::NeedMore;
    }
    let id = if v2 {
        u32::from_le_bytes([b[7], b[8], b[9], 0])
    } else {
        b[5] as u32
    };
    let crc_ok = extra_crc(id).is_some_and(|e| {
        let crc = mavlink::calculate_crc(&b[1..header_len + n], e);
        crc == u16::from_le_bytes([b[header_len + n], b[header_len + n + 1]])
    });
    if crc_ok {
        Candidate::Frame(total)
    } else {
        Candidate::Bad
    }
}

/// Scans `b` from its start, giving `each` every piece in order; returns how many bytes it
/// consumed. The rest (from a marker on) is a frame not complete yet.
pub fn scan<'a>(b: &'a [u8], each: &mut impl FnMut(Piece<'a>)) -> usize {
    let mut pos = 0;
    while pos < b.len() {
        let Some(skip) = b[pos..].iter().position(|&x| is_marker(x)) else {
            each(Piece::Noise(b.len() - pos));
            return b.len();
        };
        if skip > 0 {
            each(Piece::Noise(skip));
            pos += skip;
        }
        match candidate(&b[pos..]) {
            Candidate::NeedMore => {
                let later = (pos + 1..b.len()).find(|&j| {
                    is_marker(b[j]) && matches!(candidate(&b[j..]), Candidate::Frame(_))
                });
                match later {
                    Some(j) => {
                        each(Piece::Broken(j - pos));
                        pos = j;
                    }
                    None => return pos,
                }
            }
            Candidate::Bad => {
                each(Piece::Broken(1));
                pos += 1;
            }
            Candidate::Frame(n) => {
                each(Piece::Frame(&b[pos..pos + n]));
                pos += n;
            }
        }
    }
    pos
}

/// The scanner of one link: per datagram, or one buffer for a stream.
#[derive(Debug, Clone)]
pub struct Scanner {
    framing: Framing,
    buf: Vec<u8>,
}

impl Scanner {
    /// The scanner of a link that delivers its bytes as `framing`.
    pub fn new(framing: Framing) -> Scanner {
        Scanner {
            framing,
            buf: Vec::new(),
        }
    }

    /// How its link delivers bytes.
    pub fn framing(&self) -> Framing {
        self.framing
    }

    /// Bytes of an unfinished frame a stream holds for its next bytes (0 for datagrams).
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// Feeds one datagram ([`Framing::Datagrams`]) or the next bytes of the stream.
    pub fn push(&mut self, bytes: &[u8], each: &mut impl FnMut(Piece<'_>)) {
        match self.framing {
            Framing::Datagrams => {
                let used = scan(bytes, each);
                if used < bytes.len() {
                    each(Piece::Unfinished(bytes.len() - used));
                }
            }
            Framing::Stream => {
                self.buf.extend_from_slice(bytes);
                let used = scan(&self.buf, each);
                self.buf.drain(..used);
            }
        }
    }
}

/// What a [`FrameReader`] read, for the exit report (`gcs.json` `link`). Every byte is in one
/// place: `bytes = frame_bytes + garbage_bytes + unfinished_bytes +` what a stream still holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LinkCounters {
    /// Bytes read, and datagrams (UDP).
    pub bytes: u64,
    /// Datagrams read (UDP; 0 on a stream).
    pub datagrams: u64,
    /// Valid frames (MAVLink 1 and 2, checksum right), and their bytes.
    pub frames: u64,
    /// Bytes of the valid frames.
    pub frame_bytes: u64,
    /// Bytes outside valid frames: noise, and broken frame candidates (bad checksum, unknown
    /// id or flags, cut short).
    pub garbage_bytes: u64,
    /// Broken frame candidates.
    pub broken_frames: u64,
    /// Frames their datagram left unfinished, and their bytes: dropped (a frame never spans
    /// datagrams).
    pub unfinished_frames: u64,
    /// Bytes of the unfinished frames.
    pub unfinished_bytes: u64,
    /// Checksum right, payload not decodable (an enum value the dialect does not know).
    pub unparseable: u64,
}

/// One frame as it arrived: what it says, and its bytes (a signature is checked on these).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// What the frame says.
    pub incoming: Incoming,
    /// The frame's bytes, signature included.
    pub bytes: Vec<u8>,
}

/// MAVLink 1 and 2 frames of a ground station's link, for any sender; signed MAVLink 2 frames
/// are read with their signature ([`Frame`]) for [`crate::gate`], which checks the signature
/// of what would change the vehicle.
#[derive(Debug, Clone)]
pub struct FrameReader {
    scanner: Scanner,
    /// What it read.
    pub counters: LinkCounters,
}

impl FrameReader {
    /// The reader of a link that delivers its bytes as `framing`.
    pub fn new(framing: Framing) -> FrameReader {
        FrameReader {
            scanner: Scanner::new(framing),
            counters: LinkCounters::default(),
        }
    }

    /// Bytes of an unfinished frame a stream holds.
    pub fn buffered(&self) -> usize {
        self.scanner.buffered()
    }

    /// Feeds one datagram or the next bytes of a stream; returns the messages completed by
    /// them, in order.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Incoming> {
        self.push_frames(bytes)
            .into_iter()
            .map(|f| f.incoming)
            .collect()
    }

    /// [`FrameReader::push`], each message with its frame's bytes.
    pub fn push_frames(&mut self, bytes: &[u8]) -> Vec<Frame> {
        let c = &mut self.counters;
        c.bytes += bytes.len() as u64;
        if self.scanner.framing() == Framing::Datagrams {
            c.datagrams += 1;
        }
        let mut out = Vec::new();
        self.scanner.push(bytes, &mut |piece| match piece {
            Piece::Frame(b) => {
                c.frames += 1;
                c.frame_bytes += b.len() as u64;
                match decode(b) {
                    Some(incoming) => out.push(Frame {
                        incoming,
                        bytes: b.to_vec(),
                    }),
                    None => c.unparseable += 1,
                }
            }
            Piece::Noise(n) => c.garbage_bytes += n as u64,
            Piece::Broken(n) => {
                c.broken_frames += 1;
                c.garbage_bytes += n as u64;
            }
            Piece::Unfinished(n) => {
                c.unfinished_frames += 1;
                c.unfinished_bytes += n as u64;
            }
        });
        out
    }
}

/// One frame that arrived: its header and message, or (a command the dialect cannot decode)
/// its id and the raw payload.
// Almost every value is the large variant: boxing it would only add an allocation.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    /// A message of the dialect, with its sender.
    Message(MavHeader, MavMessage),
    /// `PARAM_SET` (23) or `PARAM_EXT_SET` (323) whose `param_type` the dialect does not
    /// define (0, or past the last): refused, never silence.
    UnknownParamType {
        /// The sender.
        header: MavHeader,
        /// `PARAM_EXT_SET` (else `PARAM_SET`).
        ext: bool,
        /// The system the set is for.
        target_system: u8,
        /// The component the set is for.
        target_component: u8,
        /// The parameter's name, NUL-padded.
        param_id: [u8; 16],
        /// The type as sent.
        param_type: u8,
    },
    /// `COMMAND_LONG` (76) or `COMMAND_INT` (75) whose command or frame is not in the dialect.
    UnknownCommand {
        /// The sender.
        header: MavHeader,
        /// The command id as sent.
        command: u16,
        /// The system the command is for.
        target_system: u8,
        /// The component the command is for.
        target_component: u8,
    },
}

/// A MAVLink 2 frame of `message` from `system_id`/`component_id` with sequence `sequence`.
pub fn encode(system_id: u8, component_id: u8, sequence: u8, message: &MavMessage) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    let header = MavHeader {
        system_id: system_id.into(),
        component_id,
        sequence,
    };
    // Writing to a Vec cannot fail.
    let _ = mavlink::write_v2_msg(&mut out, header, message);
    out
}

/// A MAVLink 2 `COMMAND_ACK` frame for a command id the dialect does not know (the typed
/// message cannot carry it): `result` UNSUPPORTED, addressed to the sender `to`.
pub fn command_ack_frame(
    system_id: u8,
    component_id: u8,
    sequence: u8,
    command: u16,
    to: &MavHeader,
) -> Vec<u8> {
    let c = command.to_le_bytes();
    // command u16, result u8, progress u8, result_param2 i32, target_system, target_component.
    let mut payload = vec![
        c[0],
        c[1],
        mav::MavResult::MAV_RESULT_UNSUPPORTED as u8,
        0,
        0,
        0,
        0,
        0,
        to.system_id as u8,
        to.component_id,
    ];
    while payload.len() > 1 && payload.last() == Some(&0) {
        payload.pop();
    }
    let mut f = vec![
        STX_V2,
        payload.len() as u8,
        0,
        0,
        sequence,
        system_id,
        component_id,
        77, // COMMAND_ACK
        0,
        0,
    ];
    f.extend(&payload);
    f.extend([0, 0]);
    write_checksum(&mut f);
    f
}

/// Writes the checksum of a MAVLink 2 frame in place (after its header or payload was made or
/// changed), with the `crc_extra` of its message id (the dialect's; 0 for an id it does not
/// know). A frame too short to hold its header, payload and checksum is left as it is; bytes
/// after the checksum (a signature) are left too.
pub fn write_checksum(frame: &mut [u8]) {
    if frame.len() < HEADER_LEN_V2 + 2 || frame[0] != STX_V2 {
        return;
    }
    let n = frame[1] as usize;
    let end = HEADER_LEN_V2 + n;
    if frame.len() < end + 2 {
        return;
    }
    let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
    let crc = mavlink::calculate_crc(&frame[1..end], MavMessage::extra_crc(id));
    frame[end..end + 2].copy_from_slice(&crc.to_le_bytes());
}

/// The sender's system id of a frame from [`scan`] (MAVLink 1 or 2).
pub fn system_id(b: &[u8]) -> u8 {
    if b[0] == STX_V2 {
        b[5]
    } else {
        b[3]
    }
}

/// The sender's component id of a whole frame (v1 or v2).
pub fn component_id(b: &[u8]) -> u8 {
    if b[0] == STX_V2 {
        b[6]
    } else {
        b[4]
    }
}

/// What one frame with a good checksum (a [`Piece::Frame`]) says; `None` when its payload
/// does not decode.
pub fn decode(b: &[u8]) -> Option<Incoming> {
    let v2 = b[0] == STX_V2;
    let header_len = if v2 { HEADER_LEN_V2 } else { 6 };
    let n = b[1] as usize;
    let (seq, sys, comp, id) = if v2 {
        (b[4], b[5], b[6], u32::from_le_bytes([b[7], b[8], b[9], 0]))
    } else {
        (b[2], b[3], b[4], b[5] as u32)
    };
    let header = MavHeader {
        system_id: sys.into(),
        component_id: comp,
        sequence: seq,
    };
    let version = if v2 {
        MavlinkVersion::V2
    } else {
        MavlinkVersion::V1
    };
    let payload = &b[header_len..header_len + n];
    match MavMessage::parse(version, id, payload) {
        Ok(m) => Some(Incoming::Message(header, m)),
        Err(_) if id == 75 || id == 76 => {
            // Both keep the command at bytes 28..30 and the targets at 30 and 31; MAVLink 2
            // drops trailing zero bytes, restored here.
            let mut p = [0u8; 35];
            let k = payload.len().min(35);
            p[..k].copy_from_slice(&payload[..k]);
            Some(Incoming::UnknownCommand {
                header,
                command: u16::from_le_bytes([p[28], p[29]]),
                target_system: p[30],
                target_component: p[31],
            })
        }
        Err(_) if id == 23 || id == 323 => Some(unknown_param_type(header, id == 323, payload)),
        Err(_) => None,
    }
}

/// A set of a type the dialect does not define, from its payload (MAVLink 2 drops trailing
/// zero bytes: restored here). `PARAM_SET`: value f32, targets at 4 and 5, `param_id` at
/// 6..22, `param_type` at 22; `PARAM_EXT_SET`: targets at 0 and 1, `param_id` at 2..18,
/// `param_type` at 146.
fn unknown_param_type(header: MavHeader, ext: bool, payload: &[u8]) -> Incoming {
    let mut p = [0u8; 147];
    let k = payload.len().min(147);
    p[..k].copy_from_slice(&payload[..k]);
    let (targets, id_at, type_at) = if ext { (0, 2, 146) } else { (4, 6, 22) };
    let mut param_id = [0u8; 16];
    param_id.copy_from_slice(&p[id_at..id_at + 16]);
    Incoming::UnknownParamType {
        header,
        ext,
        target_system: p[targets],
        target_component: p[targets + 1],
        param_id,
        param_type: p[type_at],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::endpoint::modes::{heartbeat, Observed};

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(heartbeat(&Observed::default()))
    }

    fn header(sys: u8, comp: u8) -> MavHeader {
        MavHeader {
            system_id: sys.into(),
            component_id: comp,
            sequence: 0,
        }
    }

    #[test]
    fn a_stream_is_read_as_v1_and_v2_in_any_chunking_and_noise_is_skipped() {
        let mut bytes = vec![1, 2, 0xFD, 3];
        bytes.extend(encode(255, 190, 0, &hb()));
        let mut v1 = Vec::new();
        mavlink::write_v1_msg(&mut v1, header(255, 190), &hb()).unwrap();
        bytes.extend(v1);
        for chunk in [1, 5, 1000] {
            let mut r = FrameReader::new(Framing::Stream);
            let mut got = Vec::new();
            for b in bytes.chunks(chunk) {
                got.extend(r.push(b));
            }
            assert_eq!(got.len(), 2, "chunk {chunk}");
            let c = r.counters;
            assert_eq!(c.garbage_bytes, 4);
            assert_eq!(
                c.bytes,
                c.frame_bytes + c.garbage_bytes + c.unfinished_bytes
            );
        }
    }

    /// A frame cut before its last byte in one datagram is not completed by the next
    /// datagram (another sender's): its bytes are counted as unfinished, and the next
    /// datagram's frame is read whole.
    #[test]
    fn a_frame_never_spans_datagrams() {
        let set = MavMessage::PARAM_SET(mavlink::dialects::common::PARAM_SET_DATA {
            param_value: 3.25,
            target_system: 1,
            target_component: 1,
            param_id: "k_v".into(),
            param_type: mavlink::dialects::common::MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        let whole = encode(255, 190, 0, &set);
        let cut = &whole[..whole.len() - 1];
        let beat = encode(255, 190, 1, &hb());
        let mut r = FrameReader::new(Framing::Datagrams);
        assert!(r.push(cut).is_empty());
        let got = r.push(&beat);
        assert_eq!(got.len(), 1);
        assert!(matches!(
            got[0],
            Incoming::Message(_, MavMessage::HEARTBEAT(_))
        ));
        let c = r.counters;
        assert_eq!(
            (c.unfinished_frames, c.unfinished_bytes),
            (1, cut.len() as u64)
        );
        assert_eq!((c.frames, c.datagrams, r.buffered()), (1, 2, 0));
        // On a stream the same bytes are one stream: the cut frame is dropped once the
        // heartbeat shows it cut, and the heartbeat is read.
        let mut s = FrameReader::new(Framing::Stream);
        assert!(s.push(cut).is_empty());
        assert_eq!(s.push(&beat).len(), 1);
        assert_eq!(s.counters.broken_frames, 1);
    }

    /// A frame flagged signed without its 13 signature bytes never takes them from the next
    /// datagram: the next datagram's frame is read whole, with its own signature.
    #[test]
    fn a_signature_is_never_taken_from_the_next_datagram() {
        let flagged_signed = |mut f: Vec<u8>| {
            f[2] |= IFLAG_SIGNED;
            write_checksum(&mut f);
            f
        };
        let bogus = flagged_signed(encode(7, 7, 0, &hb()));
        let mut signed = flagged_signed(encode(255, 190, 0, &hb()));
        signed.extend([0x5A; SIGNATURE_LEN]);
        let mut r = FrameReader::new(Framing::Datagrams);
        assert!(r.push_frames(&bogus).is_empty());
        let got = r.push_frames(&signed);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].bytes, signed);
        assert_eq!(r.counters.unfinished_bytes, bogus.len() as u64);
    }
}
