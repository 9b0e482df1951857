//! Dynamixel Protocol 1.0 framing, as the AX-12A speaks it.
//!
//! Instruction packet: `FF FF ID LEN INST P1..Pn CHK`, status packet:
//! `FF FF ID LEN ERR P1..Pn CHK`, with `LEN = n + 2` and `CHK` the low byte of
//! the complement of the sum of every byte from `ID` to `Pn`. Both kinds have
//! the same framing, so one [`Decoder`] serves the bus master (reading status
//! packets) and the virtual servos (reading instruction packets); which kind a
//! [`Frame`] is depends only on who is listening.

use std::fmt;

/// Every servo acts on a packet sent to this ID and none replies.
pub const BROADCAST_ID: u8 = 0xFE;
/// Highest unicast ID.
pub const MAX_ID: u8 = 0xFD;

/// Every packet starts with two of these.
const HEADER_BYTE: u8 = 0xFF;
/// Smallest LEN field: the instruction (or error) byte and the checksum.
const MIN_LENGTH_FIELD: u8 = 2;
/// Largest LEN field we accept. The manual does not give one; 0xFA keeps a
/// whole packet (LEN + 4) within 254 bytes, more than any AX-12A packet needs
/// (the control table is 50 bytes), and makes garbage with a huge LEN fail
/// fast instead of stalling the decoder while it waits for bytes.
const MAX_LENGTH_FIELD: u8 = 0xFA;
/// Most parameters one packet can carry.
const MAX_PARAMS: usize = MAX_LENGTH_FIELD as usize - 2;
/// Bytes of a packet beyond its LEN field's count: FF FF ID LEN.
const FRAME_OVERHEAD: usize = 4;
/// The decoder never holds more than this. A packet is at most 254 bytes, so
/// anything beyond is bytes nobody has asked for yet; the oldest go first.
const DECODER_CAPACITY_BYTES: usize = 4096;

/// Instruction codes.
pub mod code {
    pub const PING: u8 = 0x01;
    pub const READ: u8 = 0x02;
    pub const WRITE: u8 = 0x03;
    pub const REG_WRITE: u8 = 0x04;
    pub const ACTION: u8 = 0x05;
    pub const RESET: u8 = 0x06;
    pub const SYNC_WRITE: u8 = 0x83;
}

/// An instruction with its parameters.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Instruction {
    Ping,
    /// Read `length` bytes of the control table from `address`.
    Read {
        address: u8,
        length: u8,
    },
    /// Write `data` into the control table from `address`.
    Write {
        address: u8,
        data: Vec<u8>,
    },
    /// Like `Write`, but held until an `Action`.
    RegWrite {
        address: u8,
        data: Vec<u8>,
    },
    Action,
    /// Factory reset of the whole control table.
    Reset,
    /// Per entry (servo ID, `length` bytes written from `address`); sent to
    /// [`BROADCAST_ID`], never answered.
    SyncWrite {
        address: u8,
        length: u8,
        entries: Vec<(u8, Vec<u8>)>,
    },
}

impl Instruction {
    /// The instruction byte.
    pub fn code(&self) -> u8 {
        match self {
            Instruction::Ping => code::PING,
            Instruction::Read { .. } => code::READ,
            Instruction::Write { .. } => code::WRITE,
            Instruction::RegWrite { .. } => code::REG_WRITE,
            Instruction::Action => code::ACTION,
            Instruction::Reset => code::RESET,
            Instruction::SyncWrite { .. } => code::SYNC_WRITE,
        }
    }

    /// The parameter bytes as they go on the wire.
    ///
    /// A `SyncWrite` entry whose data is not `length` bytes long is cut or
    /// padded with zeros to `length`: the wire format has no way to carry
    /// entries of other sizes, and a well-formed packet is better than one
    /// every servo would misparse.
    pub fn params(&self) -> Vec<u8> {
        match self {
            Instruction::Ping | Instruction::Action | Instruction::Reset => Vec::new(),
            Instruction::Read { address, length } => vec![*address, *length],
            Instruction::Write { address, data } | Instruction::RegWrite { address, data } => {
                let mut params = Vec::with_capacity(1 + data.len());
                params.push(*address);
                params.extend_from_slice(data);
                params
            }
            Instruction::SyncWrite {
                address,
                length,
                entries,
            } => {
                let entry_len = 1 + usize::from(*length);
                let mut params = Vec::with_capacity(2 + entry_len * entries.len());
                params.push(*address);
                params.push(*length);
                for (id, data) in entries {
                    params.push(*id);
                    let kept = data.len().min(usize::from(*length));
                    params.extend_from_slice(&data[..kept]);
                    params.resize(params.len() + usize::from(*length) - kept, 0);
                }
                params
            }
        }
    }

    /// From an instruction frame's code and parameters; Err for unknown codes
    /// or malformed parameters (e.g. SYNC_WRITE whose params are not a whole
    /// number of (1+L)-byte entries, READ without exactly 2 params).
    ///
    /// Only the shape is checked here; whether an address or value makes sense
    /// is the servo's business (it answers with error bits, see
    /// [`crate::virtual_servo`]). A SYNC_WRITE entry for ID 0xFE or 0xFF is
    /// refused with [`DecodeError::BadId`]: no servo can own it.
    pub fn parse(code: u8, params: &[u8]) -> Result<Instruction, DecodeError> {
        let bad = |reason: &'static str| Err(DecodeError::BadParameters { code, reason });
        match code {
            code::PING | code::ACTION | code::RESET => {
                if !params.is_empty() {
                    return bad("takes no parameters");
                }
                Ok(match code {
                    code::PING => Instruction::Ping,
                    code::ACTION => Instruction::Action,
                    _ => Instruction::Reset,
                })
            }
            code::READ => match params {
                [address, length] => Ok(Instruction::Read {
                    address: *address,
                    length: *length,
                }),
                _ => bad("READ takes exactly 2 parameters (address, length)"),
            },
            code::WRITE | code::REG_WRITE => match params {
                [address, data @ ..] if !data.is_empty() => {
                    let (address, data) = (*address, data.to_vec());
                    Ok(if code == code::WRITE {
                        Instruction::Write { address, data }
                    } else {
                        Instruction::RegWrite { address, data }
                    })
                }
                _ => bad("WRITE and REG_WRITE take an address and at least one data byte"),
            },
            code::SYNC_WRITE => {
                let [address, length, rest @ ..] = params else {
                    return bad("SYNC_WRITE needs an address and a data length");
                };
                if *length == 0 {
                    return bad("SYNC_WRITE data length is 0");
                }
                let entry_len = 1 + usize::from(*length);
                if rest.is_empty() || rest.len() % entry_len != 0 {
                    return bad("SYNC_WRITE entries are not a whole number of (1 + L) bytes");
                }
                let mut entries = Vec::with_capacity(rest.len() / entry_len);
                for entry in rest.chunks_exact(entry_len) {
                    let id = entry[0];
                    if id > MAX_ID {
                        return Err(DecodeError::BadId { id });
                    }
                    entries.push((id, entry[1..].to_vec()));
                }
                Ok(Instruction::SyncWrite {
                    address: *address,
                    length: *length,
                    entries,
                })
            }
            _ => Err(DecodeError::UnknownInstruction { code }),
        }
    }
}

/// Checksum over the bytes from ID to the last parameter.
pub fn checksum(body: &[u8]) -> u8 {
    !body.iter().fold(0u8, |sum, b| sum.wrapping_add(*b))
}

/// The framing shared by instruction and status packets.
///
/// Panics if `params` exceed the 248 bytes a LEN field up to 0xFA allows:
/// that is a bug in the caller (no AX-12A instruction or reply comes near it),
/// and a silently cut packet would be worse.
fn encode_frame(id: u8, code: u8, params: &[u8]) -> Vec<u8> {
    assert!(
        params.len() <= MAX_PARAMS,
        "a Protocol 1.0 packet carries at most {MAX_PARAMS} parameters, got {}",
        params.len()
    );
    // FF FF ID LEN, the code, the parameters and the checksum.
    let mut packet = Vec::with_capacity(FRAME_OVERHEAD + 1 + params.len() + 1);
    packet.extend_from_slice(&[HEADER_BYTE, HEADER_BYTE, id, (params.len() + 2) as u8, code]);
    packet.extend_from_slice(params);
    packet.push(checksum(&packet[2..]));
    packet
}

/// FF FF ID LEN INST P.. CHK, LEN = params + 2, CHK = !(ID+LEN+INST+sum P) low byte.
pub fn encode_instruction(id: u8, instruction: &Instruction) -> Vec<u8> {
    encode_frame(id, instruction.code(), &instruction.params())
}

/// Status error byte as a set of flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct StatusError(pub u8);

impl StatusError {
    pub const INPUT_VOLTAGE: u8 = 1;
    pub const ANGLE_LIMIT: u8 = 2;
    pub const OVERHEATING: u8 = 4;
    pub const RANGE: u8 = 8;
    pub const CHECKSUM: u8 = 16;
    pub const OVERLOAD: u8 = 32;
    pub const INSTRUCTION: u8 = 64;
    /// The conditions for which the AX-12A's default Alarm Shutdown
    /// (register 18 = 36) turns the output off: a servo reporting one has
    /// Torque Limit 0 until its torque is cycled.
    pub const SHUTS_DOWN: u8 = Self::OVERLOAD | Self::OVERHEATING;

    /// Every bit with its name, highest bit first (the order of [`Self::names`]
    /// and of `Display`). Bit 7 is unused by the AX-12A but still named so
    /// that a stray bit is never hidden.
    const NAMED_BITS: [(u8, &'static str); 8] = [
        (0x80, "bit 7"),
        (Self::INSTRUCTION, "instruction"),
        (Self::OVERLOAD, "overload"),
        (Self::CHECKSUM, "checksum"),
        (Self::RANGE, "range"),
        (Self::OVERHEATING, "overheating"),
        (Self::ANGLE_LIMIT, "angle limit"),
        (Self::INPUT_VOLTAGE, "input voltage"),
    ];

    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Whether every bit of `flag` is set.
    pub fn contains(self, flag: u8) -> bool {
        self.0 & flag == flag
    }

    /// Names of the set bits, highest bit first.
    pub fn names(self) -> Vec<&'static str> {
        Self::NAMED_BITS
            .iter()
            .filter(|(bit, _)| self.0 & bit != 0)
            .map(|(_, name)| *name)
            .collect()
    }
}

impl fmt::Display for StatusError {
    /// "overload+overheating", or "none".
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            f.write_str("none")
        } else {
            f.write_str(&self.names().join("+"))
        }
    }
}

/// A servo's reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusPacket {
    pub id: u8,
    pub error: StatusError,
    pub params: Vec<u8>,
}

/// FF FF ID LEN ERR P.. CHK.
pub fn encode_status(status: &StatusPacket) -> Vec<u8> {
    encode_frame(status.id, status.error.0, &status.params)
}

/// One framed packet: `code` is the instruction byte of an instruction packet
/// or the error byte of a status packet (the framing is the same).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    pub id: u8,
    pub code: u8,
    pub params: Vec<u8>,
}

impl Frame {
    /// Reads the frame as a status packet.
    pub fn into_status(self) -> StatusPacket {
        StatusPacket {
            id: self.id,
            error: StatusError(self.code),
            params: self.params,
        }
    }

    /// Reads the frame as an instruction packet.
    pub fn instruction(&self) -> Result<Instruction, DecodeError> {
        Instruction::parse(self.code, &self.params)
    }
}

/// Why a frame or an instruction was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DecodeError {
    /// `expected` is what the bytes add up to, `got` the checksum byte received.
    BadChecksum {
        id: u8,
        expected: u8,
        got: u8,
    },
    /// A LEN field outside 2..=0xFA.
    BadLength {
        id: u8,
        length: u8,
    },
    /// An ID no servo can have where one is needed (a SYNC_WRITE entry). The
    /// decoder never reports it: 0xFF after FF FF is read as a longer header.
    BadId {
        id: u8,
    },
    UnknownInstruction {
        code: u8,
    },
    BadParameters {
        code: u8,
        reason: &'static str,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::BadChecksum { id, expected, got } => write!(
                f,
                "packet of ID {id}: checksum byte {got:#04x}, the bytes add up to {expected:#04x}"
            ),
            DecodeError::BadLength { id, length } => write!(
                f,
                "packet of ID {id}: length field {length} outside {MIN_LENGTH_FIELD}..={MAX_LENGTH_FIELD}"
            ),
            DecodeError::BadId { id } => write!(f, "ID {id:#04x} is not a servo ID"),
            DecodeError::UnknownInstruction { code } => {
                write!(f, "unknown instruction code {code:#04x}")
            }
            DecodeError::BadParameters { code, reason } => {
                write!(f, "instruction {code:#04x}: {reason}")
            }
        }
    }
}

impl std::error::Error for DecodeError {}

/// Stream decoder: push bytes as they arrive, take frames out.
///
/// It holds at most 4 KiB; pushing more before taking frames out drops the
/// oldest bytes (counted in [`Decoder::discarded_bytes`]).
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    /// Bytes received and not yet consumed start at `buffer[start]`; the
    /// consumed prefix is dropped on the next push so that frames are taken
    /// out without moving the rest of the buffer each time.
    buffer: Vec<u8>,
    start: usize,
    discarded_bytes: u64,
}

impl Decoder {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&mut self, bytes: &[u8]) {
        self.buffer.drain(..self.start);
        self.start = 0;
        // Of a push larger than the whole capacity only the newest part can be kept.
        let bytes = if bytes.len() > DECODER_CAPACITY_BYTES {
            let skipped = bytes.len() - DECODER_CAPACITY_BYTES;
            self.discard_all_buffered();
            self.discarded_bytes += skipped as u64;
            &bytes[skipped..]
        } else {
            bytes
        };
        let overflow = (self.buffer.len() + bytes.len()).saturating_sub(DECODER_CAPACITY_BYTES);
        if overflow > 0 {
            self.buffer.drain(..overflow);
            self.discarded_bytes += overflow as u64;
        }
        self.buffer.extend_from_slice(bytes);
    }

    /// Next complete frame, an error for a corrupt one (after which decoding
    /// resynchronises on the next FF FF), or None when more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Result<Frame, DecodeError>> {
        loop {
            let pending = &self.buffer[self.start..];
            let Some(header_at) = pending
                .windows(2)
                .position(|pair| pair == [HEADER_BYTE, HEADER_BYTE])
            else {
                // No header yet; a last FF may be the first half of one.
                let keep = usize::from(pending.last() == Some(&HEADER_BYTE));
                self.discard(pending.len() - keep);
                return None;
            };
            self.discard(header_at);
            let pending = &self.buffer[self.start..];
            let &id = pending.get(2)?;
            if id == HEADER_BYTE {
                // FF FF FF: the real header may start one byte later.
                self.discard(1);
                continue;
            }
            let &length = pending.get(3)?;
            if !(MIN_LENGTH_FIELD..=MAX_LENGTH_FIELD).contains(&length) {
                // The FF FF was garbage; hunt again right after it.
                self.start += 2;
                return Some(Err(DecodeError::BadLength { id, length }));
            }
            let total = usize::from(length) + FRAME_OVERHEAD;
            let packet = pending.get(..total)?;
            let expected = checksum(&packet[2..total - 1]);
            let got = packet[total - 1];
            if expected != got {
                // Drop only the header: the real next packet may start inside
                // what looked like this one's body.
                self.start += 2;
                return Some(Err(DecodeError::BadChecksum { id, expected, got }));
            }
            let frame = Frame {
                id,
                code: packet[4],
                params: packet[5..total - 1].to_vec(),
            };
            self.start += total;
            return Some(Ok(frame));
        }
    }

    /// Forgets every buffered byte (not counted as discarded: the caller asked).
    pub fn clear(&mut self) {
        self.buffer.clear();
        self.start = 0;
    }

    /// Bytes received and not yet consumed.
    pub fn buffered_len(&self) -> usize {
        self.buffer.len() - self.start
    }

    /// Bytes thrown away while hunting for FF FF (garbage), since creation.
    ///
    /// Counts bytes skipped before a header, the extra FF of FF FF FF and
    /// bytes dropped because the buffer was full. The FF FF of a packet
    /// reported as an error is not counted (the error accounts for it), but
    /// the rest of that packet is, as it is hunted through.
    pub fn discarded_bytes(&self) -> u64 {
        self.discarded_bytes
    }

    fn discard(&mut self, count: usize) {
        self.start += count;
        self.discarded_bytes += count as u64;
    }

    fn discard_all_buffered(&mut self) {
        self.discarded_bytes += self.buffered_len() as u64;
        self.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_model::rng::SplitMix64;

    fn decode_all(bytes: &[u8]) -> Vec<Result<Frame, DecodeError>> {
        let mut decoder = Decoder::new();
        decoder.push(bytes);
        std::iter::from_fn(|| decoder.next_frame()).collect()
    }

    fn frame(id: u8, code: u8, params: &[u8]) -> Frame {
        Frame {
            id,
            code,
            params: params.to_vec(),
        }
    }

    #[test]
    fn manual_ping_example() {
        let bytes = encode_instruction(1, &Instruction::Ping);
        assert_eq!(bytes, [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB]);
        assert_eq!(decode_all(&bytes), [Ok(frame(1, code::PING, &[]))]);
    }

    #[test]
    fn manual_write_example() {
        let write = Instruction::Write {
            address: 0x0C,
            data: vec![0x64, 0xAA],
        };
        let bytes = encode_instruction(1, &write);
        assert_eq!(
            bytes,
            [0xFF, 0xFF, 0x01, 0x05, 0x03, 0x0C, 0x64, 0xAA, 0xDC]
        );
        let frames = decode_all(&bytes);
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].as_ref().unwrap().instruction(), Ok(write));
    }

    #[test]
    fn manual_read_temperature_example() {
        let read = Instruction::Read {
            address: 0x2B,
            length: 1,
        };
        let bytes = encode_instruction(1, &read);
        assert_eq!(bytes, [0xFF, 0xFF, 0x01, 0x04, 0x02, 0x2B, 0x01, 0xCC]);

        // The reply: no error, 32 degrees.
        let reply = StatusPacket {
            id: 1,
            error: StatusError::default(),
            params: vec![0x20],
        };
        let reply_bytes = encode_status(&reply);
        assert_eq!(reply_bytes, [0xFF, 0xFF, 0x01, 0x03, 0x00, 0x20, 0xDB]);
        let frames = decode_all(&reply_bytes);
        assert_eq!(frames.len(), 1);
        let status = frames[0].clone().unwrap().into_status();
        assert_eq!(status, reply);
        assert_eq!(status.params[0], 32);
    }

    #[test]
    fn manual_sync_write_example() {
        // Goal position and moving speed of IDs 0..3 (address 0x1E, 4 bytes
        // each). The manual's checksum 0x12 agrees with the formula:
        // !(0xFE + 0x18 + 0x83 + sum of params) = !0xED = 0x12.
        let sync = Instruction::SyncWrite {
            address: 0x1E,
            length: 4,
            entries: vec![
                (0, vec![0x10, 0x00, 0x50, 0x01]),
                (1, vec![0x20, 0x02, 0x60, 0x03]),
                (2, vec![0x30, 0x00, 0x70, 0x01]),
                (3, vec![0x20, 0x02, 0x80, 0x03]),
            ],
        };
        let expected = [
            0xFF, 0xFF, 0xFE, 0x18, 0x83, 0x1E, 0x04, 0x00, 0x10, 0x00, 0x50, 0x01, 0x01, 0x20,
            0x02, 0x60, 0x03, 0x02, 0x30, 0x00, 0x70, 0x01, 0x03, 0x20, 0x02, 0x80, 0x03, 0x12,
        ];
        let body = &expected[2..expected.len() - 1];
        assert_eq!(checksum(body), 0x12);
        let bytes = encode_instruction(BROADCAST_ID, &sync);
        assert_eq!(bytes, expected);
        // LEN = (L + 1) N + 4.
        assert_eq!(usize::from(bytes[3]), (4 + 1) * 4 + 4);
        let frames = decode_all(&bytes);
        assert_eq!(frames.len(), 1);
        let frame = frames[0].as_ref().unwrap();
        assert_eq!(frame.id, BROADCAST_ID);
        assert_eq!(frame.instruction(), Ok(sync));
    }

    fn every_instruction() -> Vec<Instruction> {
        vec![
            Instruction::Ping,
            Instruction::Read {
                address: 36,
                length: 4,
            },
            Instruction::Write {
                address: 30,
                data: vec![0x00, 0x02],
            },
            Instruction::RegWrite {
                address: 30,
                data: vec![0xFF, 0x03, 0xFF],
            },
            Instruction::Action,
            Instruction::Reset,
            Instruction::SyncWrite {
                address: 30,
                length: 2,
                entries: vec![(1, vec![0xFF, 0x01]), (0xFD, vec![0x00, 0xFF])],
            },
        ]
    }

    #[test]
    fn every_instruction_round_trips() {
        for instruction in every_instruction() {
            let bytes = encode_instruction(7, &instruction);
            assert_eq!(usize::from(bytes[3]), instruction.params().len() + 2);
            let frames = decode_all(&bytes);
            assert_eq!(frames.len(), 1, "{instruction:?}");
            let frame = frames[0].as_ref().unwrap();
            assert_eq!((frame.id, frame.code), (7, instruction.code()));
            assert_eq!(frame.params, instruction.params());
            assert_eq!(frame.instruction().as_ref(), Ok(&instruction));
        }
    }

    #[test]
    fn status_round_trips() {
        let status = StatusPacket {
            id: 0xFD,
            error: StatusError(StatusError::OVERLOAD | StatusError::RANGE),
            params: vec![0xFF, 0xFF, 0x00],
        };
        let frames = decode_all(&encode_status(&status));
        assert_eq!(frames, [Ok(frame(0xFD, 0x28, &[0xFF, 0xFF, 0x00]))]);
        assert_eq!(frames[0].clone().unwrap().into_status(), status);
    }

    #[test]
    fn sync_write_entries_are_fitted_to_the_length() {
        let sync = Instruction::SyncWrite {
            address: 30,
            length: 2,
            entries: vec![(1, vec![5]), (2, vec![6, 7, 8])],
        };
        assert_eq!(sync.params(), [30, 2, 1, 5, 0, 2, 6, 7]);
    }

    #[test]
    fn parse_refuses_malformed_parameters() {
        let bad_params = |code, params: &[u8]| {
            matches!(
                Instruction::parse(code, params),
                Err(DecodeError::BadParameters { code: c, .. }) if c == code
            )
        };
        assert!(bad_params(code::PING, &[1]));
        assert!(bad_params(code::ACTION, &[1]));
        assert!(bad_params(code::RESET, &[0, 0]));
        assert!(bad_params(code::READ, &[]));
        assert!(bad_params(code::READ, &[36]));
        assert!(bad_params(code::READ, &[36, 2, 0]));
        assert!(bad_params(code::WRITE, &[]));
        assert!(bad_params(code::WRITE, &[30]));
        assert!(bad_params(code::REG_WRITE, &[30]));
        assert!(bad_params(code::SYNC_WRITE, &[]));
        assert!(bad_params(code::SYNC_WRITE, &[30]));
        assert!(bad_params(code::SYNC_WRITE, &[30, 2]));
        assert!(bad_params(code::SYNC_WRITE, &[30, 0, 1, 2]));
        assert!(bad_params(code::SYNC_WRITE, &[30, 2, 1, 0, 2, 2]));
        assert!(bad_params(code::SYNC_WRITE, &[30, 2, 1, 0, 2, 2, 0, 0, 3]));
        assert_eq!(
            Instruction::parse(code::SYNC_WRITE, &[30, 1, 0xFE, 0]),
            Err(DecodeError::BadId { id: 0xFE })
        );
        assert_eq!(
            Instruction::parse(0x92, &[]),
            Err(DecodeError::UnknownInstruction { code: 0x92 })
        );
        assert_eq!(
            Instruction::parse(0x00, &[]),
            Err(DecodeError::UnknownInstruction { code: 0x00 })
        );
        // Errors read as sentences.
        let message = Instruction::parse(code::READ, &[]).unwrap_err().to_string();
        assert!(message.contains("READ"), "{message}");
    }

    #[test]
    fn status_error_names_and_display() {
        assert_eq!(StatusError(0).to_string(), "none");
        assert!(StatusError(0).is_empty());
        let both = StatusError(StatusError::OVERLOAD | StatusError::OVERHEATING);
        assert_eq!(both.to_string(), "overload+overheating");
        assert!(both.contains(StatusError::OVERLOAD));
        assert!(both.contains(StatusError::OVERLOAD | StatusError::OVERHEATING));
        assert!(!both.contains(StatusError::RANGE));
        assert_eq!(
            StatusError(0x7F).names(),
            [
                "instruction",
                "overload",
                "checksum",
                "range",
                "overheating",
                "angle limit",
                "input voltage"
            ]
        );
        assert_eq!(StatusError(0x80).to_string(), "bit 7");
    }

    #[test]
    fn garbage_before_a_packet_is_skipped_and_counted() {
        let mut bytes = vec![0x00, 0x12, 0xFF, 0x34, 0xFE];
        bytes.extend(encode_instruction(1, &Instruction::Ping));
        bytes.extend([0x55, 0x66]);
        bytes.extend(encode_instruction(2, &Instruction::Action));
        let mut decoder = Decoder::new();
        decoder.push(&bytes);
        assert_eq!(decoder.next_frame(), Some(Ok(frame(1, code::PING, &[]))));
        assert_eq!(decoder.next_frame(), Some(Ok(frame(2, code::ACTION, &[]))));
        assert_eq!(decoder.next_frame(), None);
        assert_eq!(decoder.discarded_bytes(), 7);
        assert_eq!(decoder.buffered_len(), 0);
    }

    #[test]
    fn bad_checksum_then_the_next_packet_is_found() {
        let mut corrupt = encode_instruction(
            3,
            &Instruction::Write {
                address: 30,
                data: vec![0x00, 0x02],
            },
        );
        let last = corrupt.len() - 1;
        corrupt[last] ^= 0x01;
        let good = encode_instruction(4, &Instruction::Ping);
        let mut bytes = corrupt.clone();
        bytes.extend(&good);
        let frames = decode_all(&bytes);
        assert_eq!(
            frames,
            [
                Err(DecodeError::BadChecksum {
                    id: 3,
                    expected: corrupt[last] ^ 0x01,
                    got: corrupt[last],
                }),
                Ok(frame(4, code::PING, &[])),
            ]
        );
    }

    #[test]
    fn packet_hidden_in_a_bad_packet_body_is_found() {
        // A truncated packet (its LEN claims more bytes than came) followed by a
        // real one: the LEN swallows the real packet, the checksum fails, and the
        // real packet is found inside.
        let mut bytes = vec![0xFF, 0xFF, 0x05, 0x0A, 0x03];
        let good = encode_instruction(6, &Instruction::Ping);
        bytes.extend(&good);
        bytes.extend([0x00; 8]);
        let frames = decode_all(&bytes);
        assert!(matches!(
            frames[0],
            Err(DecodeError::BadChecksum { id: 5, .. })
        ));
        assert_eq!(frames[1..], [Ok(frame(6, code::PING, &[]))]);
    }

    #[test]
    fn bad_length_restarts_right_after_the_header() {
        for length in [0u8, 1, 0xFB, 0xFE] {
            let mut bytes = vec![0xFF, 0xFF, 0x01, length];
            bytes.extend(encode_instruction(1, &Instruction::Reset));
            assert_eq!(
                decode_all(&bytes),
                [
                    Err(DecodeError::BadLength { id: 1, length }),
                    Ok(frame(1, code::RESET, &[]))
                ],
                "LEN {length}"
            );
        }
    }

    #[test]
    fn longer_header_is_accepted() {
        for extra in 1..4 {
            let mut bytes = vec![0xFF; extra];
            bytes.extend(encode_instruction(1, &Instruction::Ping));
            assert_eq!(decode_all(&bytes), [Ok(frame(1, code::PING, &[]))]);
        }
        // All FF: nothing, ever, and the buffer stays small.
        let mut decoder = Decoder::new();
        decoder.push(&[0xFF; 100]);
        assert_eq!(decoder.next_frame(), None);
        assert!(decoder.buffered_len() <= 2);
    }

    #[test]
    fn truncated_packet_waits_for_the_rest() {
        let bytes = encode_instruction(
            1,
            &Instruction::Read {
                address: 36,
                length: 2,
            },
        );
        for split in 0..bytes.len() {
            let mut decoder = Decoder::new();
            decoder.push(&bytes[..split]);
            assert_eq!(decoder.next_frame(), None, "split at {split}");
            assert_eq!(decoder.buffered_len(), split);
            decoder.push(&bytes[split..]);
            assert_eq!(
                decoder.next_frame(),
                Some(Ok(frame(1, code::READ, &[36, 2]))),
                "split at {split}"
            );
            assert_eq!(decoder.next_frame(), None);
            assert_eq!(decoder.discarded_bytes(), 0);
        }
    }

    #[test]
    fn clear_forgets_a_partial_packet() {
        let mut decoder = Decoder::new();
        decoder.push(&[0xFF, 0xFF, 0x01, 0x04, 0x02]);
        assert_eq!(decoder.next_frame(), None);
        decoder.clear();
        assert_eq!(decoder.buffered_len(), 0);
        decoder.push(&encode_instruction(2, &Instruction::Ping));
        assert_eq!(decoder.next_frame(), Some(Ok(frame(2, code::PING, &[]))));
    }

    #[test]
    fn buffer_is_capped() {
        let mut decoder = Decoder::new();
        decoder.push(&[0x00; 10_000]);
        assert!(decoder.buffered_len() <= DECODER_CAPACITY_BYTES);
        for _ in 0..10 {
            decoder.push(&[0xFF, 0xFF, 0x01, 0xFA]);
            decoder.push(&[0x00; 1000]);
            assert!(decoder.buffered_len() <= DECODER_CAPACITY_BYTES);
        }
        decoder.push(&encode_instruction(1, &Instruction::Ping));
        let frames: Vec<_> = std::iter::from_fn(|| decoder.next_frame()).collect();
        assert_eq!(frames.last(), Some(&Ok(frame(1, code::PING, &[]))));
    }

    #[test]
    #[should_panic(expected = "at most 248 parameters")]
    fn oversized_packet_is_refused_by_the_encoder() {
        let _ = encode_instruction(
            1,
            &Instruction::Write {
                address: 0,
                data: vec![0; 248],
            },
        );
    }

    /// Random bytes where FF, small LENs and valid IDs are common, so the
    /// header, length and checksum paths are all exercised.
    fn random_byte(rng: &mut SplitMix64) -> u8 {
        match rng.next_u64() % 4 {
            0 => 0xFF,
            1 => (rng.next_u64() % 8) as u8,
            _ => rng.next_u64() as u8,
        }
    }

    fn random_instruction(rng: &mut SplitMix64) -> Instruction {
        let bytes = |rng: &mut SplitMix64, n: u64| -> Vec<u8> {
            (0..n).map(|_| rng.next_u64() as u8).collect()
        };
        let address = rng.next_u64() as u8;
        let data_len = 1 + rng.next_u64() % 40;
        match rng.next_u64() % 7 {
            0 => Instruction::Ping,
            1 => Instruction::Read {
                address,
                length: rng.next_u64() as u8,
            },
            2 => Instruction::Write {
                address,
                data: bytes(rng, data_len),
            },
            3 => Instruction::RegWrite {
                address,
                data: bytes(rng, data_len),
            },
            4 => Instruction::Action,
            5 => Instruction::Reset,
            _ => {
                let length = 1 + (rng.next_u64() % 6) as u8;
                let count = 1 + rng.next_u64() % 18;
                let entries = (0..count)
                    .map(|_| {
                        let id = (rng.next_u64() % (u64::from(MAX_ID) + 1)) as u8;
                        (id, bytes(rng, u64::from(length)))
                    })
                    .collect();
                Instruction::SyncWrite {
                    address,
                    length,
                    entries,
                }
            }
        }
    }

    /// Pushes `bytes` in random chunks, taking frames out after each push.
    fn push_in_chunks(
        rng: &mut SplitMix64,
        decoder: &mut Decoder,
        bytes: &[u8],
        out: &mut Vec<Result<Frame, DecodeError>>,
    ) {
        let mut rest = bytes;
        while !rest.is_empty() {
            let chunk = (1 + rng.next_u64() % 40).min(rest.len() as u64) as usize;
            decoder.push(&rest[..chunk]);
            rest = &rest[chunk..];
            assert!(decoder.buffered_len() <= DECODER_CAPACITY_BYTES);
            out.extend(std::iter::from_fn(|| decoder.next_frame()));
            // Once it says "need more", what is left is at most one partial packet.
            assert!(decoder.buffered_len() <= usize::from(MAX_LENGTH_FIELD) + FRAME_OVERHEAD);
        }
    }

    #[test]
    fn random_bytes_never_panic_and_stay_bounded() {
        let mut rng = SplitMix64::new(0xD1CE);
        let mut decoder = Decoder::new();
        let mut frames = Vec::new();
        let (mut frames_seen, mut errors_seen) = (0u64, 0u64);
        for round in 0..200_000 {
            let len = rng.next_u64() % 64;
            let bytes: Vec<u8> = (0..len).map(|_| random_byte(&mut rng)).collect();
            push_in_chunks(&mut rng, &mut decoder, &bytes, &mut frames);
            errors_seen += frames.iter().filter(|f| f.is_err()).count() as u64;
            for frame in frames.drain(..).flatten() {
                frames_seen += 1;
                // Whatever is decoded is a consistent frame: it re-encodes to
                // bytes the decoder takes back as the same frame.
                assert!(frame.params.len() <= MAX_PARAMS);
                assert_ne!(frame.id, HEADER_BYTE);
                let _ = frame.instruction();
                let again = encode_frame(frame.id, frame.code, &frame.params);
                assert_eq!(decode_all(&again), [Ok(frame)]);
            }
            if round % 1000 == 0 {
                // Now and then a large push without taking frames out.
                let big: Vec<u8> = (0..rng.next_u64() % 6000)
                    .map(|_| random_byte(&mut rng))
                    .collect();
                decoder.push(&big);
                assert!(decoder.buffered_len() <= DECODER_CAPACITY_BYTES);
            }
        }
        // The random bytes did reach every path, not just the hunt.
        eprintln!("random bytes: {frames_seen} frames, {errors_seen} errors");
        assert!(frames_seen > 100 && errors_seen > 10_000);
    }

    #[test]
    fn packets_between_garbage_without_ff_are_all_recovered_in_order() {
        let mut rng = SplitMix64::new(42);
        let mut total_packets = 0;
        for _ in 0..20_000 {
            let mut decoder = Decoder::new();
            let mut stream = Vec::new();
            let mut sent = Vec::new();
            let mut garbage_len = 0u64;
            for _ in 0..1 + rng.next_u64() % 8 {
                let garbage: Vec<u8> = (0..rng.next_u64() % 20)
                    .map(|_| (rng.next_u64() % 0xFF) as u8)
                    .collect();
                garbage_len += garbage.len() as u64;
                stream.extend(garbage);
                let id = (rng.next_u64() % (u64::from(BROADCAST_ID) + 1)) as u8;
                if rng.next_u64().is_multiple_of(2) {
                    let instruction = random_instruction(&mut rng);
                    stream.extend(encode_instruction(id, &instruction));
                    sent.push((
                        Frame {
                            id,
                            code: instruction.code(),
                            params: instruction.params(),
                        },
                        Some(instruction),
                    ));
                } else {
                    let status = StatusPacket {
                        id,
                        error: StatusError(rng.next_u64() as u8),
                        params: (0..rng.next_u64() % 50)
                            .map(|_| rng.next_u64() as u8)
                            .collect(),
                    };
                    stream.extend(encode_status(&status));
                    sent.push((
                        Frame {
                            id,
                            code: status.error.0,
                            params: status.params,
                        },
                        None,
                    ));
                }
            }
            let mut received = Vec::new();
            push_in_chunks(&mut rng, &mut decoder, &stream, &mut received);
            let received: Vec<Frame> = received
                .into_iter()
                .map(|r| r.expect("no error between clean garbage"))
                .collect();
            assert_eq!(received.len(), sent.len());
            for (got, (frame, instruction)) in received.iter().zip(&sent) {
                assert_eq!(got, frame);
                if let Some(instruction) = instruction {
                    assert_eq!(got.instruction().as_ref(), Ok(instruction));
                }
            }
            assert_eq!(decoder.discarded_bytes(), garbage_len);
            assert_eq!(decoder.buffered_len(), 0);
            total_packets += sent.len();
        }
        assert!(total_packets > 50_000);
    }
}
