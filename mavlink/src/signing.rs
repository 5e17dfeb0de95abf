//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>) over raw
//! frames, as [`crate::frame::FrameReader`] cuts them and `igc-gcs` writes them.
//!
//! A signed frame sets bit 0 of the incompatibility flags and carries 13 more bytes after the
//! checksum: the link id, a 48-bit timestamp (10 us units since 2015-01-01 00:00:00 UTC) and
//! the first 6 bytes of `SHA-256(key + header + payload + checksum + link id + timestamp)`. The
//! hash is the `mavlink` crate's ([`mavlink::MAVLinkV2MessageRaw::calculate_signature`]); the
//! replay rules are here, so that their clock is an argument and each refusal has its reason:
//!
//! - a stream is `(link id, system id, component id)`; a frame whose timestamp is not greater
//!   than the last accepted one of its stream is a replay;
//! - the first frame of a stream is refused when its timestamp is more than one minute
//!   (6 000 000 units) behind the vehicle's timestamp;
//! - the vehicle's timestamp is the larger of its clock and the newest accepted timestamp, and
//!   every frame it signs has a timestamp at least 1 above the one before.
//!
//! # The key file
//!
//! 32 bytes of key, from a file that only its owner may read (mode `0600` or `0400`: a file
//! that group or others can read is refused, naming the file and its mode, as ssh refuses a
//! private key). Its text, without surrounding whitespace, is either
//!
//! - exactly 64 hexadecimal digits: the key itself, or
//! - a passphrase (one line, anything else): the key is `SHA-256(passphrase)`, which is what
//!   MAVProxy's `signing setup PASSPHRASE` and `signing key PASSPHRASE` use
//!   (`mavproxy_signing.py`, `passphrase_to_key`), so the same passphrase on both ends is the
//!   same key.

use crate::frame::{write_checksum, HEADER_LEN_V2, IFLAG_SIGNED, SIGNATURE_LEN, STX_V2};
use mavlink::{consts, MAVLinkV2MessageRaw};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The signing timestamp's epoch: 2015-01-01 00:00:00 UTC, s after the Unix epoch.
pub const EPOCH_2015_S: u64 = 1_420_070_400;
/// One minute in timestamp units (10 us): how far behind the vehicle's timestamp a new
/// stream's first frame may be.
pub const ONE_MINUTE: u64 = 6_000_000;
/// The largest 48-bit timestamp.
pub const MAX_TIMESTAMP: u64 = (1 << 48) - 1;

/// A 32-byte secret key. `Debug` does not show it.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; 32]);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Key(..)")
    }
}

impl Key {
    /// The key of these 32 bytes.
    pub fn from_bytes(bytes: [u8; 32]) -> Key {
        Key(bytes)
    }

    /// `SHA-256(passphrase)`: MAVProxy's `signing setup PASSPHRASE`.
    pub fn from_passphrase(passphrase: &str) -> Key {
        Key(Sha256::digest(passphrase.as_bytes()).into())
    }

    /// The key a key file's text stands for (module docs); `Err` says what is wrong with it.
    pub fn parse(text: &str) -> Result<Key, String> {
        let t = text.trim();
        if t.is_empty() {
            return Err("empty (expected 64 hex digits or a passphrase)".into());
        }
        if t.lines().count() > 1 {
            return Err(
                "more than one line (expected 64 hex digits or a one-line passphrase)".into(),
            );
        }
        if t.len() == 64 && t.bytes().all(|b| b.is_ascii_hexdigit()) {
            let mut key = [0u8; 32];
            for (i, k) in key.iter_mut().enumerate() {
                // Two hex digits: cannot fail after the check above.
                *k = u8::from_str_radix(&t[2 * i..2 * i + 2], 16).unwrap_or(0);
            }
            return Ok(Key(key));
        }
        Ok(Key::from_passphrase(t))
    }

    /// Reads a key file: refused when it is not a regular file or group or others may read
    /// or write it.
    pub fn from_file(path: &Path) -> Result<Key, String> {
        use std::os::unix::fs::PermissionsExt;
        let name = path.display();
        let meta =
            std::fs::metadata(path).map_err(|e| format!("signing key {name}: cannot read: {e}"))?;
        if !meta.is_file() {
            return Err(format!("signing key {name}: not a regular file"));
        }
        let mode = meta.permissions().mode() & 0o7777;
        if mode & 0o077 != 0 {
            return Err(format!(
                "signing key {name}: mode {mode:04o} lets group or others at it; only its owner \
                 may read it (chmod 600 {name})"
            ));
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("signing key {name}: cannot read: {e}"))?;
        Key::parse(&text).map_err(|why| format!("signing key {name}: {why}"))
    }
}

/// The key file a scenario names (`[gcs] signing_key`), relative to the scenario file's folder.
pub fn key_file(scenario_file: &Path, signing_key: Option<&Path>) -> Option<std::path::PathBuf> {
    let key = signing_key?;
    Some(match scenario_file.parent() {
        Some(dir) => dir.join(key),
        None => key.to_path_buf(),
    })
}

/// A signing timestamp (10 us units since 2015-01-01 UTC) of a time after the Unix epoch.
pub fn timestamp_of(since_unix_epoch: Duration) -> u64 {
    let us = since_unix_epoch
        .as_micros()
        .saturating_sub(EPOCH_2015_S as u128 * 1_000_000);
    (us / 10).min(MAX_TIMESTAMP as u128) as u64
}

/// The signing timestamp of the system clock now (0 before 2015).
pub fn timestamp_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, timestamp_of)
}

/// The signature block of a signed MAVLink 2 frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SignatureFields {
    /// The link id of the sender.
    pub link_id: u8,
    /// The signing timestamp (10 us units since 2015-01-01 UTC).
    pub timestamp: u64,
    /// The first 6 bytes of the SHA-256 hash.
    pub value: [u8; 6],
}

fn payload_len(frame: &[u8]) -> usize {
    frame[1] as usize
}

/// The signature block of `frame`, when it is a complete signed MAVLink 2 frame.
pub fn signature_fields(frame: &[u8]) -> Option<SignatureFields> {
    if frame.len() < HEADER_LEN_V2 || frame[0] != STX_V2 || frame[2] & IFLAG_SIGNED == 0 {
        return None;
    }
    let at = HEADER_LEN_V2 + payload_len(frame) + 2;
    let s = frame.get(at..at + SIGNATURE_LEN)?;
    let mut ts = [0u8; 8];
    ts[..6].copy_from_slice(&s[1..7]);
    let mut value = [0u8; 6];
    value.copy_from_slice(&s[7..13]);
    Some(SignatureFields {
        link_id: s[0],
        timestamp: u64::from_le_bytes(ts),
        value,
    })
}

/// The signature `key` gives a complete signed MAVLink 2 frame (its own signature bytes are
/// not used): the `mavlink` crate's hash over the frame's bytes.
pub fn signature(key: &Key, frame: &[u8]) -> [u8; 6] {
    let mut buf = [0u8; consts::MAX_FRAME_SIZE];
    let n = frame.len().min(buf.len());
    buf[..n].copy_from_slice(&frame[..n]);
    let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
    let mut out = [0u8; 6];
    raw.calculate_signature(&key.0, &mut out);
    out
}

/// Equal in a time that does not depend on where the first difference is.
fn same(a: &[u8; 6], b: &[u8; 6]) -> bool {
    a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

/// What [`Signing::check`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Check {
    /// Signed with the key, and newer than its stream's last frame.
    Valid,
    /// Not signed (MAVLink 1, or MAVLink 2 without the flag).
    Unsigned,
    /// Signed, but not with this key (or altered on the way).
    BadSignature,
    /// Signed with the key, timestamp not above its stream's last accepted one.
    Replayed,
    /// Signed with the key, the first of its stream, more than a minute behind the vehicle.
    TooOld,
}

/// One link's signing: the key, the link id the vehicle signs with, the vehicle's timestamp and
/// the last accepted timestamp of each stream. Streams are only added by frames signed with the
/// key, so a sender without it cannot grow the table.
#[derive(Debug, Clone)]
pub struct Signing {
    key: Key,
    link_id: u8,
    timestamp: u64,
    streams: HashMap<(u8, u8, u8), u64>,
}

impl Signing {
    /// The signing of one link with `key`, signing as `link_id`, no stream seen yet.
    pub fn new(key: Key, link_id: u8) -> Signing {
        Signing {
            key,
            link_id,
            timestamp: 0,
            streams: HashMap::new(),
        }
    }

    /// The vehicle's timestamp at clock time `now` (timestamp units).
    pub fn timestamp(&self, now: u64) -> u64 {
        self.timestamp.max(now)
    }

    /// Signs an unsigned MAVLink 2 frame in place: sets the flag, recomputes the checksum
    /// (it covers the flags; [`write_checksum`]), appends the signature block. The timestamp
    /// is the vehicle's at `now`, at least 1 above the last one signed.
    pub fn sign(&mut self, frame: &mut Vec<u8>, now: u64) {
        let n = payload_len(frame);
        frame.truncate(HEADER_LEN_V2 + n);
        frame[2] |= IFLAG_SIGNED;
        frame.extend([0, 0]);
        write_checksum(frame);
        let ts = now.max(self.timestamp.saturating_add(1)).min(MAX_TIMESTAMP);
        self.timestamp = ts;
        frame.push(self.link_id);
        frame.extend(&ts.to_le_bytes()[..6]);
        frame.extend([0u8; 6]);
        let sig = signature(&self.key, frame);
        let at = frame.len() - 6;
        frame[at..].copy_from_slice(&sig);
    }

    /// Checks a complete frame (good checksum) at clock time `now`; a valid one moves its
    /// stream, and the vehicle's timestamp when it is newer.
    pub fn check(&mut self, frame: &[u8], now: u64) -> Check {
        let Some(s) = signature_fields(frame) else {
            return Check::Unsigned;
        };
        if !same(&signature(&self.key, frame), &s.value) {
            return Check::BadSignature;
        }
        let stream = (s.link_id, frame[5], frame[6]);
        match self.streams.get(&stream) {
            Some(&last) if s.timestamp <= last => return Check::Replayed,
            None if s.timestamp.saturating_add(ONE_MINUTE) < self.timestamp(now) => {
                return Check::TooOld
            }
            _ => {}
        }
        self.streams.insert(stream, s.timestamp);
        self.timestamp = self.timestamp.max(s.timestamp);
        Check::Valid
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common as mav;

    /// pymavlink 2.4.50 (`tests/requirements.txt`), an independent implementation:
    ///
    /// ```python
    /// from pymavlink.dialects.v20 import common as mav
    /// m = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    /// m.signing.secret_key = bytes(range(32)); m.signing.link_id = 7
    /// m.signing.timestamp = 0x123456789A; m.signing.sign_outgoing = True
    /// m.seq = 42
    /// m.param_set_encode(1, 1, b"k_v", 2.5, 9).pack(m).hex()
    /// ```
    const PYMAVLINK_PARAM_SET: &str =
        "fd1701002affbe170000 0000204001016b5f760000000000000000000000000009 2d52 07 9a7856341200 a8b42b7c20fd";

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.split_whitespace().collect();
        (0..s.len() / 2)
            .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap())
            .collect()
    }

    fn key() -> Key {
        let mut k = [0u8; 32];
        for (i, b) in k.iter_mut().enumerate() {
            *b = i as u8;
        }
        Key::from_bytes(k)
    }

    fn param_set(value: f32) -> Vec<u8> {
        let m = mav::MavMessage::PARAM_SET(mav::PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: "k_v".into(),
            param_type: mav::MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        crate::frame::encode(255, 190, 42, &m)
    }

    #[test]
    fn a_frame_pymavlink_signed_checks_and_we_sign_it_the_same() {
        let want = hex(PYMAVLINK_PARAM_SET);
        let f = signature_fields(&want).unwrap();
        assert_eq!((f.link_id, f.timestamp), (7, 0x12_3456_789A));
        assert_eq!(signature(&key(), &want), f.value);
        // Our own signing of the same unsigned frame, same link id and timestamp: same bytes.
        let mut s = Signing::new(key(), 7);
        let mut mine = param_set(2.5);
        s.sign(&mut mine, 0x12_3456_789A);
        assert_eq!(mine, want);
        let mut v = Signing::new(key(), 0);
        assert_eq!(v.check(&want, 0x12_3456_789A), Check::Valid);
    }

    #[test]
    fn a_wrong_key_or_an_altered_byte_is_a_bad_signature() {
        let good = hex(PYMAVLINK_PARAM_SET);
        let now = 0x12_3456_789A;
        let mut other = Signing::new(Key::from_passphrase("not the key"), 0);
        assert_eq!(other.check(&good, now), Check::BadSignature);
        let mut s = Signing::new(key(), 0);
        for i in [1, 5, 12, 35, 38] {
            let mut bad = good.clone();
            bad[i] ^= 1;
            assert_eq!(s.check(&bad, now), Check::BadSignature, "byte {i}");
        }
        assert_eq!(s.check(&param_set(2.5), now), Check::Unsigned);
        // MAVLink 1 cannot be signed.
        let mut v1 = Vec::new();
        let header = mavlink::MavHeader {
            system_id: 255u8.into(),
            component_id: 190,
            sequence: 0,
        };
        mavlink::write_v1_msg(
            &mut v1,
            header,
            &mav::MavMessage::HEARTBEAT(Default::default()),
        )
        .unwrap();
        assert_eq!(s.check(&v1, now), Check::Unsigned);
    }

    #[test]
    fn replays_and_stale_new_streams_are_refused_per_stream() {
        let now = 1_000 * ONE_MINUTE;
        let mut gcs = Signing::new(key(), 3);
        let mut vehicle = Signing::new(key(), 0);
        let mut frame = |ts: u64| {
            let mut f = param_set(1.0);
            gcs.timestamp = 0; // sign with exactly `ts`
            gcs.sign(&mut f, ts);
            f
        };
        let first = frame(now - 10);
        assert_eq!(vehicle.check(&first, now), Check::Valid);
        assert_eq!(vehicle.check(&first, now), Check::Replayed);
        assert_eq!(vehicle.check(&frame(now - 11), now), Check::Replayed);
        assert_eq!(vehicle.check(&frame(now - 9), now), Check::Valid);
        // A known stream may lag the clock (its frames were queued); a new one may not lag by
        // more than a minute.
        assert_eq!(
            vehicle.check(&frame(now - 9 + 1), now + 10 * ONE_MINUTE),
            Check::Valid
        );
        let mut late = param_set(1.0);
        let mut gcs2 = Signing::new(key(), 4); // another link id: another stream
        gcs2.sign(&mut late, now - ONE_MINUTE - 1);
        assert_eq!(vehicle.check(&late, now), Check::TooOld);
        let mut ok = param_set(1.0);
        let mut gcs3 = Signing::new(key(), 5);
        gcs3.sign(&mut ok, now - ONE_MINUTE);
        assert_eq!(vehicle.check(&ok, now), Check::Valid);
        // An accepted timestamp ahead of the clock moves the vehicle's timestamp.
        let mut ahead = param_set(1.0);
        let mut gcs4 = Signing::new(key(), 6);
        gcs4.sign(&mut ahead, now + 5 * ONE_MINUTE);
        assert_eq!(vehicle.check(&ahead, now), Check::Valid);
        assert_eq!(vehicle.timestamp(now), now + 5 * ONE_MINUTE);
        let mut out = param_set(1.0);
        vehicle.sign(&mut out, now);
        assert_eq!(
            signature_fields(&out).unwrap().timestamp,
            now + 5 * ONE_MINUTE + 1
        );
    }

    #[test]
    fn what_the_vehicle_signs_is_strictly_increasing_and_readable() {
        let mut s = Signing::new(key(), 0);
        let hb = mav::MavMessage::HEARTBEAT(Default::default());
        let mut last = 0;
        for now in [100, 100, 100, 50, 200] {
            let mut f = crate::frame::encode(1, 1, 0, &hb);
            s.sign(&mut f, now);
            let ts = signature_fields(&f).unwrap().timestamp;
            assert!(ts > last && ts >= now, "{ts} after {last} at {now}");
            last = ts;
            let mut r = crate::frame::FrameReader::new(crate::frame::Framing::Datagrams);
            let got = r.push(&f);
            assert_eq!((got.len(), r.counters.garbage_bytes), (1, 0));
            assert_eq!(Signing::new(key(), 9).check(&f, now), Check::Valid);
        }
    }

    #[test]
    fn key_files_are_hex_or_a_passphrase_and_private() {
        let hexkey: String = (0..32).map(|i| format!("{i:02x}")).collect();
        assert_eq!(Key::parse(&format!("{hexkey}\n")).unwrap(), key());
        // MAVProxy: hashlib.sha256(b"hello").digest().
        let want = hex("2cf24dba5fb0a30e26e83b2ac5b9e29e1b161e5c1fa7425e73043362938b9824");
        assert_eq!(
            Key::parse("hello\n").unwrap(),
            Key::from_bytes(want.try_into().unwrap())
        );
        assert!(Key::parse(" \n").unwrap_err().contains("empty"));
        assert!(Key::parse("a\nb")
            .unwrap_err()
            .contains("more than one line"));
        assert_eq!(format!("{:?}", key()), "Key(..)");

        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("igc-signing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("key");
        std::fs::write(&path, "hello\n").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = Key::from_file(&path).unwrap_err();
        assert!(
            e.contains(&path.display().to_string()) && e.contains("mode 0644"),
            "{e}"
        );
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(Key::from_file(&path).unwrap(), Key::parse("hello").unwrap());
        let e = Key::from_file(&dir.join("nope")).unwrap_err();
        assert!(e.contains("nope") && e.contains("cannot read"), "{e}");
        let e = Key::from_file(&dir).unwrap_err();
        assert!(e.contains("not a regular file"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
        let sc = Path::new("scenarios/x.toml");
        assert_eq!(
            key_file(sc, Some(Path::new("k"))),
            Some(Path::new("scenarios/k").to_path_buf())
        );
        assert_eq!(
            key_file(sc, Some(Path::new("/etc/k"))),
            Some(Path::new("/etc/k").to_path_buf())
        );
        assert_eq!(key_file(sc, None), None);
    }

    #[test]
    fn timestamps_count_10_us_from_2015() {
        assert_eq!(timestamp_of(Duration::from_secs(EPOCH_2015_S)), 0);
        assert_eq!(timestamp_of(Duration::from_secs(EPOCH_2015_S + 1)), 100_000);
        assert_eq!(timestamp_of(Duration::from_secs(1)), 0);
        assert!(timestamp_now() > timestamp_of(Duration::from_secs(1_700_000_000)));
    }
}
