//! FTP (`FILE_TRANSFER_PROTOCOL`): there is no file system. `TerminateSession` and
//! `ResetSessions` are ACKed (no session is open); every other opcode is NAKed ([`answer`]), so
//! a client gives up at once instead of retrying.

use super::{Answer, Endpoint};
use mavlink::dialects::common as mav;
use mavlink::MavHeader;

/// Opcode `TerminateSession`: ACKed (no session is open).
pub const TERMINATE_SESSION: u8 = 1;
/// Opcode `ResetSessions`: ACKed.
pub const RESET_SESSIONS: u8 = 2;
/// The answer opcode of a success.
pub const ACK: u8 = 128;
/// The answer opcode of a failure; its error code is the first data byte.
pub const NAK: u8 = 129;
/// NAK error `Fail` (here: the file system is read only).
pub const ERR_FAIL: u8 = 1;
/// NAK error `InvalidSession` (no session is open).
pub const ERR_INVALID_SESSION: u8 = 4;
/// NAK error `UnknownCommand`.
pub const ERR_UNKNOWN_COMMAND: u8 = 7;
/// NAK error `FileNotFound`.
pub const ERR_FILE_NOT_FOUND: u8 = 10;

/// The answer to an FTP request payload (`seq` u16, `session`, `opcode`, `size`, `req_opcode`,
/// `burst_complete`, padding, `offset` u32, data): `seq + 1`, the request's session and opcode
/// as `req_opcode`. No files: `ListDirectory` (3), `OpenFileRO` (4), `RemoveFile` (8),
/// `RemoveDirectory` (10), `TruncateFile` (12), `Rename` (13), `CalcFileCRC32` (14) NAK
/// `FileNotFound`; `ReadFile` (5), `WriteFile` (7), `BurstReadFile` (15) `InvalidSession`;
/// `CreateFile` (6), `CreateDirectory` (9), `OpenFileWO` (11) `Fail` (read only); anything
/// else `UnknownCommand`. `TerminateSession` and `ResetSessions` are ACKed.
pub fn answer(request: &[u8; 251]) -> [u8; 251] {
    let seq = u16::from_le_bytes([request[0], request[1]]).wrapping_add(1);
    let opcode = request[3];
    let mut out = [0u8; 251];
    out[..2].copy_from_slice(&seq.to_le_bytes());
    out[2] = request[2];
    out[5] = opcode;
    match opcode {
        TERMINATE_SESSION | RESET_SESSIONS => {
            out[3] = ACK;
        }
        _ => {
            out[3] = NAK;
            out[4] = 1;
            out[12] = match opcode {
                3 | 4 | 8 | 10 | 12 | 13 | 14 => ERR_FILE_NOT_FOUND,
                5 | 7 | 15 => ERR_INVALID_SESSION,
                6 | 9 | 11 => ERR_FAIL,
                _ => ERR_UNKNOWN_COMMAND,
            };
        }
    }
    out
}

impl Endpoint {
    /// The answer to an FTP request, addressed to its sender.
    pub(super) fn ftp(&mut self, from: &MavHeader, m: &mav::FILE_TRANSFER_PROTOCOL_DATA) -> Answer {
        self.counters.ftp_requests += 1;
        Answer::Message(mav::MavMessage::FILE_TRANSFER_PROTOCOL(
            mav::FILE_TRANSFER_PROTOCOL_DATA {
                target_network: 0,
                target_system: from.system_id as u8,
                target_component: from.component_id,
                payload: answer(&m.payload),
            },
        ))
    }
}
