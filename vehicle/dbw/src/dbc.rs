//! A DBC-driven CAN codec: physical signal values to [`CanFrame`]s and back,
//! with the layout of every message read from a DBC file (parsed by the
//! `can-dbc` crate), never hand-written per signal.
//!
//! The Movebox protocol (`config/dbc/movebox.dbc`) is the main user: Tandem's
//! drive-by-wire driver sends `MB_STEER_CMD`, `MB_LONG_CMD` and `MB_BODY_CMD`
//! and reads `MB_STATUS`, `MB_STEER_STATUS`, `MB_WHEEL_SPEEDS` and
//! `MB_MOTION_STATUS`. The same codec reads other vehicles' databases (the
//! real Toyota powertrain DBC of the cross-check tests is all Motorola).
//!
//! # Bit layouts
//! Both DBC byte orders, signed (two's complement) and unsigned integers of
//! 1 to 64 bits, `physical = raw * factor + offset`:
//! - Intel (`@1`, little-endian): the start bit is the signal's least
//!   significant bit; bits ascend through byte boundaries.
//! - Motorola (`@0`, big-endian): the start bit is the signal's most
//!   significant bit in the DBC "sawtooth" numbering (bit `8 * byte + bit in
//!   byte`, LSB = 0); the signal continues towards less significant bits and
//!   from bit 0 of one byte to bit 7 of the next, as Vector CANdb++ and
//!   cantools read it.
//!
//! Encoding rounds to the nearest raw value and refuses, with the message and
//! the signal named, a value that is not finite, outside the signal's DBC
//! `[min, max]` (when `min < max`; a slack of a millionth of a scale step
//! absorbs floating-point noise) or not representable in its bits: nothing
//! is ever wrapped or silently clamped. Signals not given encode as raw 0.
//!
//! # Movebox frame integrity
//! Every Movebox frame carries a 4-bit alive counter `<PREFIX>_ALIVE` (bits
//! 52..55) and a checksum byte `<PREFIX>_CHECKSUM` (byte 7, bits 56..63):
//! `checksum = ((id & 0xFF) + (id >> 8) + len + data[0] + … + data[6]) mod 256`,
//! the checksum byte itself excluded (Toyota style). See [`movebox_checksum`],
//! [`Database::encode_with_integrity`] and [`Database::check_integrity`].
//!
//! # Known limits
//! Messages the codec cannot handle still load (so a real vehicle DBC with a
//! few exotic messages stays usable) but are marked
//! [`MessageDef::unsupported`], and encoding or decoding them returns
//! [`CodecError::Unsupported`] with the reason:
//! - multiplexed signals (`M`, `mN`, `SG_MUL_VAL_`);
//! - CAN FD (more than 8 data bytes);
//! - IEEE float signals (`SIG_VALTYPE_ … : 1` or `2`);
//! - ids that are neither 11-bit standard nor flagged extended (bit 31), which
//!   `can-dbc` 10 would silently truncate to 16 bits (the loader reads the id
//!   of each `BO_` line itself to catch this); signals outside the frame,
//!   wider than 64 bits, or with a zero or non-finite factor.
//!
//! Value tables (`VAL_`) are kept as documentation ([`SignalDef::choices`]);
//! encoding and decoding use numbers only. Overlapping signals are not an
//! error at load time (real DBCs have them); [`MessageDef::overlapping_signals`]
//! finds them.
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::frame::{CanFrame, FrameError};

/// A DBC file that cannot be used at all.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    /// The file cannot be read.
    #[error("cannot read DBC file {}: {source}", .path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Neither UTF-8 nor Windows-1252 text.
    #[error("DBC file {} is neither UTF-8 nor Windows-1252 text", .path.display())]
    Encoding {
        /// The file.
        path: PathBuf,
    },
    /// Not valid DBC syntax.
    #[error("cannot parse DBC file {}: {source}", .path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's complaint.
        #[source]
        source: can_dbc::DbcError,
    },
    /// Valid syntax, inconsistent content (duplicate names or ids).
    #[error("DBC file {}: {reason}", .path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// Why a message of a loaded database cannot be encoded or decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Unsupported {
    /// Multiplexed signals.
    #[error("multiplexed signal {signal} (multiplexing is not supported)")]
    Multiplexed {
        /// The first multiplexor or multiplexed signal.
        signal: String,
    },
    /// More than 8 data bytes.
    #[error("{len} data bytes: CAN FD is not supported, classic CAN carries at most 8")]
    CanFd {
        /// Declared length.
        len: u64,
    },
    /// An IEEE float signal.
    #[error("signal {signal} is an IEEE float (float signals are not supported)")]
    FloatSignal {
        /// The signal.
        signal: String,
    },
    /// An id that is neither a valid 11-bit standard id nor flagged extended.
    #[error("id {raw} ({raw:#x}) is neither an 11-bit standard id nor flagged extended (bit 31)")]
    BadId {
        /// The id as written in the file.
        raw: u64,
    },
    /// A signal of 0 or more than 64 bits.
    #[error("signal {signal} is {size} bits wide (1 to 64 supported)")]
    SignalSize {
        /// The signal.
        signal: String,
        /// Its width.
        size: u64,
    },
    /// A signal reaching beyond the message's data bytes.
    #[error("signal {signal} lies outside the {len}-byte frame")]
    OutsideFrame {
        /// The signal.
        signal: String,
        /// The message length.
        len: u64,
    },
    /// A zero or non-finite factor, or a non-finite offset.
    #[error("signal {signal} has factor {factor} and offset {offset}")]
    BadScale {
        /// The signal.
        signal: String,
        /// Its factor.
        factor: f64,
        /// Its offset.
        offset: f64,
    },
}

/// A value or frame that cannot be encoded or decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    /// No message of that name.
    #[error("no message {0} in the DBC")]
    UnknownMessage(String),
    /// No message with the frame's id.
    #[error("no message with {} id {id:#x} in the DBC", if *.extended { "extended" } else { "standard" })]
    UnknownId {
        /// The id.
        id: u32,
        /// Whether extended.
        extended: bool,
    },
    /// The message has no signal of that name.
    #[error("message {message} has no signal {signal}")]
    UnknownSignal {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// A signal given twice.
    #[error("{message}.{signal} given more than once")]
    DuplicateSignal {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// NaN or infinite.
    #[error("{message}.{signal} = {value} is not a finite number")]
    NotFinite {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The value.
        value: f64,
    },
    /// Outside the signal's DBC `[min, max]`.
    #[error("{message}.{signal} = {value} is outside its range [{min}, {max}]")]
    OutOfRange {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The value.
        value: f64,
        /// DBC minimum.
        min: f64,
        /// DBC maximum.
        max: f64,
    },
    /// The raw value does not fit the signal's bits.
    #[error("{message}.{signal} = {value} needs raw value {raw}, which does not fit {bits} {} bits", if *.signed { "signed" } else { "unsigned" })]
    NotRepresentable {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The value.
        value: f64,
        /// The rounded raw value it needs.
        raw: f64,
        /// Signal width.
        bits: u32,
        /// Two's complement or not.
        signed: bool,
    },
    /// A frame shorter than its message.
    #[error("frame {id:#x} of {len} bytes is too short for {message} ({need} bytes)")]
    ShortFrame {
        /// The message.
        message: String,
        /// The id.
        id: u32,
        /// The frame's length.
        len: u8,
        /// The message's length.
        need: u8,
    },
    /// The message cannot be handled by this codec.
    #[error("message {message} is not supported: {reason}")]
    Unsupported {
        /// The message.
        message: String,
        /// Why.
        reason: Unsupported,
    },
    /// The message has no (unique) alive counter and checksum byte.
    #[error("message {message} has no Movebox integrity signals: {reason}")]
    NoIntegrity {
        /// The message.
        message: String,
        /// What is missing.
        reason: String,
    },
    /// An alive counter or checksum given by the caller to
    /// [`Database::encode_with_integrity`], which sets them itself.
    #[error("{message}.{signal} is set by encode_with_integrity, not by the caller")]
    Reserved {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// The resulting frame is not a valid classic CAN frame.
    #[error("message {message}: {source}")]
    Frame {
        /// The message.
        message: String,
        /// Why.
        #[source]
        source: FrameError,
    },
}

/// A frame that fails the Movebox integrity check.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntegrityError {
    /// Unknown id, short frame, message without integrity signals.
    #[error(transparent)]
    Codec(#[from] CodecError),
    /// The checksum byte does not match the frame.
    #[error("{message} (id {id:#x}): checksum {found:#04x}, expected {expected:#04x}")]
    BadChecksum {
        /// The message.
        message: String,
        /// The id.
        id: u32,
        /// Computed from the frame.
        expected: u8,
        /// Carried by the frame.
        found: u8,
    },
}

/// One signal, copied out of `can-dbc`'s types.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalDef {
    /// Name.
    pub name: String,
    /// DBC start bit: the LSB for Intel, the MSB (sawtooth numbering) for
    /// Motorola.
    pub start_bit: u32,
    /// Width in bits.
    pub size: u32,
    /// Intel (`@1`) rather than Motorola (`@0`).
    pub little_endian: bool,
    /// Two's complement rather than unsigned.
    pub signed: bool,
    /// `physical = raw * factor + offset`.
    pub factor: f64,
    /// See `factor`.
    pub offset: f64,
    /// DBC minimum of the physical value (no range when `min >= max`).
    pub min: f64,
    /// DBC maximum of the physical value.
    pub max: f64,
    /// Unit.
    pub unit: String,
    /// Receiving nodes.
    pub receivers: Vec<String>,
    /// `CM_ SG_` comment.
    pub comment: Option<String>,
    /// `VAL_` table: raw value and its name.
    pub choices: Vec<(i64, String)>,
}

impl SignalDef {
    /// Half-open range of raw values the bits hold, as f64 (exact up to 64
    /// bits since the bounds are powers of two).
    fn raw_bounds(&self) -> (f64, f64) {
        if self.signed {
            let half = 2f64.powi(self.size as i32 - 1);
            (-half, half - 1.0)
        } else {
            (0.0, 2f64.powi(self.size as i32) - 1.0)
        }
    }

    fn mask(&self) -> u64 {
        if self.size >= 64 {
            u64::MAX
        } else {
            (1u64 << self.size) - 1
        }
    }

    /// Shift of the signal's LSB in the frame read as a little-endian
    /// (Intel) or big-endian (Motorola) u64, or `None` when the signal does
    /// not fit `len` bytes.
    fn shift(&self, len: u32) -> Option<u32> {
        if self.size == 0 || self.size > 64 {
            return None;
        }
        if self.little_endian {
            // Bit b of the DBC numbering is bit b of the little-endian u64.
            let end = self.start_bit.checked_add(self.size)?;
            (end <= 8 * len).then_some(self.start_bit)
        } else {
            // Big-endian linear position p (p = 0: MSB of byte 0) is bit
            // 63 - p of the big-endian u64; the DBC start bit names the MSB.
            let msb = (self.start_bit / 8) * 8 + 7 - self.start_bit % 8;
            let lsb = msb.checked_add(self.size - 1)?;
            (lsb < 8 * len).then(|| 63 - lsb)
        }
    }

    /// The raw bits of this signal in `data` (bits beyond the signal zero).
    pub fn extract(&self, data: &[u8; 8]) -> u64 {
        let Some(shift) = self.shift(8) else { return 0 };
        let word = if self.little_endian {
            u64::from_le_bytes(*data)
        } else {
            u64::from_be_bytes(*data)
        };
        (word >> shift) & self.mask()
    }

    /// Writes the low `size` bits of `raw` into `data`, other bits kept.
    pub fn insert(&self, data: &mut [u8; 8], raw: u64) {
        let Some(shift) = self.shift(8) else { return };
        let field = self.mask() << shift;
        if self.little_endian {
            let word = (u64::from_le_bytes(*data) & !field) | ((raw & self.mask()) << shift);
            *data = word.to_le_bytes();
        } else {
            let word = (u64::from_be_bytes(*data) & !field) | ((raw & self.mask()) << shift);
            *data = word.to_be_bytes();
        }
    }

    /// The frame bits this signal occupies: bit `8 * byte + bit` of the
    /// result is set when the signal uses that bit.
    pub fn bit_mask(&self) -> u64 {
        let mut d = [0u8; 8];
        self.insert(&mut d, u64::MAX);
        u64::from_le_bytes(d)
    }

    /// Raw bits (from [`SignalDef::extract`]) to the physical value.
    pub fn to_physical(&self, bits: u64) -> f64 {
        let raw = if self.signed && self.size < 64 && (bits >> (self.size - 1)) & 1 == 1 {
            (bits | !self.mask()) as i64 as f64
        } else if self.signed {
            bits as i64 as f64
        } else {
            bits as f64
        };
        raw * self.factor + self.offset
    }

    /// The physical value to raw bits, refusing what does not fit.
    fn to_raw(&self, message: &str, value: f64) -> Result<u64, CodecError> {
        let err_names = || (message.to_string(), self.name.clone());
        if !value.is_finite() {
            let (message, signal) = err_names();
            return Err(CodecError::NotFinite { message, signal, value });
        }
        if self.min < self.max {
            let slack = 1e-6 * self.factor.abs();
            if value < self.min - slack || value > self.max + slack {
                let (message, signal) = err_names();
                return Err(CodecError::OutOfRange {
                    message,
                    signal,
                    value,
                    min: self.min,
                    max: self.max,
                });
            }
        }
        let raw = ((value - self.offset) / self.factor).round();
        let (lo, hi) = self.raw_bounds();
        if !(raw >= lo && raw <= hi) {
            let (message, signal) = err_names();
            return Err(CodecError::NotRepresentable {
                message,
                signal,
                value,
                raw,
                bits: self.size,
                signed: self.signed,
            });
        }
        Ok(if self.signed {
            (raw as i64 as u64) & self.mask()
        } else {
            raw as u64
        })
    }

    /// One scale step, `|factor|`.
    pub fn step(&self) -> f64 {
        self.factor.abs()
    }
}

/// One message, copied out of `can-dbc`'s types.
#[derive(Debug, Clone, PartialEq)]
pub struct MessageDef {
    /// Name.
    pub name: String,
    /// Arbitration id (without the DBC's extended flag).
    pub id: u32,
    /// 29-bit extended id.
    pub extended: bool,
    /// Data length in bytes (saturated at 255 for nonsense lengths).
    pub len: u8,
    /// Signals in DBC order.
    pub signals: Vec<SignalDef>,
    /// Transmitting node (`None` for `Vector__XXX`).
    pub sender: Option<String>,
    /// `CM_ BO_` comment.
    pub comment: Option<String>,
    /// `GenMsgCycleTime` attribute, when set for this message.
    pub cycle_time_ms: Option<u64>,
    /// Why the codec refuses this message, if it does.
    pub unsupported: Option<Unsupported>,
}

impl MessageDef {
    /// The signal called `name`.
    pub fn signal(&self, name: &str) -> Option<&SignalDef> {
        self.signals.iter().find(|s| s.name == name)
    }

    /// Pairs of signals that share a frame bit.
    pub fn overlapping_signals(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for (i, a) in self.signals.iter().enumerate() {
            for b in &self.signals[i + 1..] {
                if a.bit_mask() & b.bit_mask() != 0 {
                    out.push((a.name.clone(), b.name.clone()));
                }
            }
        }
        out
    }

    /// The Movebox integrity signals: the alive counter `<P>_ALIVE` and the
    /// checksum `<P>_CHECKSUM` sharing one prefix `<P>` (so `FAULT_CHECKSUM`
    /// of `MB_STATUS`, which has no `FAULT_ALIVE`, is an ordinary signal),
    /// checked to have the Movebox layout: 8-byte frame, the checksum an
    /// unsigned Intel byte at bit 56, the counter unsigned and at most 8 bits.
    pub fn integrity_signals(&self) -> Result<(&SignalDef, &SignalDef), CodecError> {
        let mut pairs = self.signals.iter().filter_map(|alive| {
            let prefix = alive.name.strip_suffix("_ALIVE")?;
            let checksum = self.signal(&format!("{prefix}_CHECKSUM"))?;
            Some((alive, checksum))
        });
        let (alive, checksum) = match (pairs.next(), pairs.next()) {
            (Some(pair), None) => pair,
            (None, _) => {
                return Err(CodecError::NoIntegrity {
                    message: self.name.clone(),
                    reason: "no pair of signals <P>_ALIVE and <P>_CHECKSUM".to_string(),
                })
            }
            (Some((a, _)), Some((b, _))) => {
                return Err(CodecError::NoIntegrity {
                    message: self.name.clone(),
                    reason: format!("several alive counters with a checksum ({}, {})", a.name, b.name),
                })
            }
        };
        let ok = self.len == 8
            && checksum.start_bit == 56
            && checksum.size == 8
            && checksum.little_endian
            && !checksum.signed
            && !alive.signed
            && alive.size <= 8
            && alive.bit_mask() & checksum.bit_mask() == 0;
        if !ok {
            return Err(CodecError::NoIntegrity {
                message: self.name.clone(),
                reason: format!(
                    "{} must be an unsigned Intel byte at bit 56 of an 8-byte frame, {} unsigned and at most 8 bits",
                    checksum.name, alive.name
                ),
            });
        }
        Ok((alive, checksum))
    }

    fn check_supported(&self) -> Result<(), CodecError> {
        match &self.unsupported {
            None => Ok(()),
            Some(reason) => Err(CodecError::Unsupported {
                message: self.name.clone(),
                reason: reason.clone(),
            }),
        }
    }
}

/// A decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// The message's name.
    pub message: String,
    /// Physical values in DBC order.
    pub signals: Vec<(String, f64)>,
}

impl Decoded {
    /// The physical value of signal `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.signals.iter().find(|(n, _)| n == name).map(|&(_, v)| v)
    }
}

/// A loaded DBC database.
#[derive(Debug, Clone)]
pub struct Database {
    path: PathBuf,
    nodes: Vec<String>,
    messages: Vec<MessageDef>,
    by_name: HashMap<String, usize>,
    by_id: HashMap<(u32, bool), usize>,
}

/// The Movebox checksum: `((id & 0xFF) + (id >> 8) + len + data[0] + … +
/// data[6]) mod 256`. Byte 7, the checksum itself, is excluded; bytes 0..6
/// are summed whatever `len` (bytes beyond a frame's length are zero).
pub fn movebox_checksum(id: u32, data: &[u8; 8], len: u8) -> u8 {
    let sum = data[..7].iter().fold(
        (id & 0xFF).wrapping_add(id >> 8).wrapping_add(u32::from(len)),
        |s, &b| s.wrapping_add(u32::from(b)),
    );
    (sum & 0xFF) as u8
}

fn numeric(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

/// The id written on each `BO_` line, by message name. `can-dbc` 10 casts a
/// standard id to u16 without a check, so an invalid id such as 0x40140639
/// (bit 30 set, bit 31 clear) would become 0x0639; reading the number here
/// lets the loader refuse it instead.
fn written_ids(text: &str) -> HashMap<&str, u64> {
    let mut ids = HashMap::new();
    for line in text.lines() {
        let mut tok = line.split_whitespace();
        if tok.next() != Some("BO_") {
            continue;
        }
        let (Some(id), Some(name)) = (tok.next(), tok.next()) else {
            continue;
        };
        if let Ok(id) = id.parse::<u64>() {
            ids.insert(name.trim_end_matches(':'), id);
        }
    }
    ids
}

impl Database {
    /// Reads and parses a DBC file (UTF-8, or Windows-1252 as older tools
    /// write it).
    pub fn load(path: &Path) -> Result<Database, DbcError> {
        let bytes = std::fs::read(path).map_err(|source| DbcError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        match std::str::from_utf8(&bytes) {
            Ok(text) => Self::parse(text, path),
            Err(_) => {
                let text = can_dbc::decode_cp1252(&bytes).ok_or_else(|| DbcError::Encoding {
                    path: path.to_path_buf(),
                })?;
                Self::parse(&text, path)
            }
        }
    }

    /// Parses DBC text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Database, DbcError> {
        let invalid = |reason: String| DbcError::Invalid {
            path: path.to_path_buf(),
            reason,
        };
        let dbc = can_dbc::Dbc::try_from(text).map_err(|source| DbcError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        let written = written_ids(text);
        let mut messages = Vec::with_capacity(dbc.messages.len());
        let mut by_name = HashMap::new();
        let mut by_id = HashMap::new();
        for m in &dbc.messages {
            let (id, extended) = match m.id {
                can_dbc::MessageId::Standard(id) => (u32::from(id), false),
                can_dbc::MessageId::Extended(id) => (id, true),
            };
            let mut unsupported = None;
            let raw = written.get(m.name.as_str()).copied().unwrap_or(u64::from(m.id.raw()));
            let valid = if raw >> 31 == 0 {
                raw <= 0x7FF
            } else {
                raw >> 32 == 0 && raw & 0x7FFF_FFFF <= 0x1FFF_FFFF
            };
            if !valid {
                // Also the pseudo-message VECTOR__INDEPENDENT_SIG_MSG (0xC0000000).
                unsupported = Some(Unsupported::BadId { raw });
            } else if m.size > 8 {
                unsupported = Some(Unsupported::CanFd { len: m.size });
            }
            let mut signals = Vec::with_capacity(m.signals.len());
            for s in &m.signals {
                if signals.iter().any(|d: &SignalDef| d.name == s.name) {
                    return Err(invalid(format!("message {} has two signals named {}", m.name, s.name)));
                }
                let choices = dbc
                    .value_descriptions_for_signal(m.id, &s.name)
                    .map(|v| v.iter().map(|c| (c.id, c.description.clone())).collect())
                    .unwrap_or_default();
                let def = SignalDef {
                    name: s.name.clone(),
                    start_bit: u32::try_from(s.start_bit).unwrap_or(u32::MAX),
                    size: u32::try_from(s.size).unwrap_or(u32::MAX),
                    little_endian: s.byte_order == can_dbc::ByteOrder::LittleEndian,
                    signed: s.value_type == can_dbc::ValueType::Signed,
                    factor: s.factor,
                    offset: s.offset,
                    min: numeric(&s.min),
                    max: numeric(&s.max),
                    unit: s.unit.clone(),
                    receivers: s.receivers.clone(),
                    comment: dbc.signal_comment(m.id, &s.name).map(str::to_string),
                    choices,
                };
                if unsupported.is_none() {
                    unsupported = Self::signal_problem(&dbc, m, s, &def);
                }
                signals.push(def);
            }
            if let Some(x) = dbc.extended_multiplex.iter().find(|x| x.message_id == m.id) {
                unsupported = unsupported.or(Some(Unsupported::Multiplexed {
                    signal: x.signal_name.clone(),
                }));
            }
            let cycle_time_ms = match dbc.message_attribute(m.id, "GenMsgCycleTime") {
                Some(can_dbc::AttributeValue::Uint(v)) => Some(*v),
                Some(can_dbc::AttributeValue::Int(v)) => u64::try_from(*v).ok(),
                Some(can_dbc::AttributeValue::Double(v)) if *v >= 0.0 => Some(v.round() as u64),
                _ => None,
            };
            let def = MessageDef {
                name: m.name.clone(),
                id,
                extended,
                len: u8::try_from(m.size).unwrap_or(u8::MAX),
                signals,
                sender: m.transmitter.clone(),
                comment: dbc.message_comment(m.id).map(str::to_string),
                cycle_time_ms,
                unsupported,
            };
            let index = messages.len();
            if by_name.insert(def.name.clone(), index).is_some() {
                return Err(invalid(format!("two messages named {}", def.name)));
            }
            if !matches!(def.unsupported, Some(Unsupported::BadId { .. })) {
                if let Some(other) = by_id.insert((id, extended), index) {
                    let other: &MessageDef = &messages[other];
                    return Err(invalid(format!(
                        "messages {} and {} share id {id:#x}",
                        other.name, def.name
                    )));
                }
            }
            messages.push(def);
        }
        Ok(Database {
            path: path.to_path_buf(),
            nodes: dbc.nodes.iter().map(|n| n.0.clone()).collect(),
            messages,
            by_name,
            by_id,
        })
    }

    /// The first reason a signal makes its message unsupported.
    fn signal_problem(
        dbc: &can_dbc::Dbc,
        m: &can_dbc::Message,
        s: &can_dbc::Signal,
        def: &SignalDef,
    ) -> Option<Unsupported> {
        let signal = || s.name.clone();
        if s.multiplexer_indicator != can_dbc::MultiplexIndicator::Plain {
            return Some(Unsupported::Multiplexed { signal: signal() });
        }
        if let Some(t) = dbc.extended_value_type_for_signal(m.id, &s.name) {
            if *t != can_dbc::SignalExtendedValueType::SignedOrUnsignedInteger {
                return Some(Unsupported::FloatSignal { signal: signal() });
            }
        }
        if s.size == 0 || s.size > 64 {
            return Some(Unsupported::SignalSize {
                signal: signal(),
                size: s.size,
            });
        }
        if def.shift(m.size as u32).is_none() {
            return Some(Unsupported::OutsideFrame {
                signal: signal(),
                len: m.size,
            });
        }
        if def.factor == 0.0 || !def.factor.is_finite() || !def.offset.is_finite() {
            return Some(Unsupported::BadScale {
                signal: signal(),
                factor: def.factor,
                offset: def.offset,
            });
        }
        None
    }

    /// The file this database was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Node names (`BU_`).
    pub fn nodes(&self) -> &[String] {
        &self.nodes
    }

    /// Every message, in file order (unsupported ones included).
    pub fn messages(&self) -> &[MessageDef] {
        &self.messages
    }

    /// The message called `name`.
    pub fn message(&self, name: &str) -> Option<&MessageDef> {
        self.by_name.get(name).map(|&i| &self.messages[i])
    }

    /// The message with this id (messages with an invalid id are not found).
    pub fn message_by_id(&self, id: u32, extended: bool) -> Option<&MessageDef> {
        self.by_id.get(&(id, extended)).map(|&i| &self.messages[i])
    }

    fn supported(&self, name: &str) -> Result<&MessageDef, CodecError> {
        let m = self
            .message(name)
            .ok_or_else(|| CodecError::UnknownMessage(name.to_string()))?;
        m.check_supported()?;
        Ok(m)
    }

    fn encode_def(&self, m: &MessageDef, values: &[(&str, f64)]) -> Result<CanFrame, CodecError> {
        let mut data = [0u8; 8];
        let mut given: Vec<&str> = Vec::with_capacity(values.len());
        for &(name, value) in values {
            let s = m.signal(name).ok_or_else(|| CodecError::UnknownSignal {
                message: m.name.clone(),
                signal: name.to_string(),
            })?;
            if given.contains(&name) {
                return Err(CodecError::DuplicateSignal {
                    message: m.name.clone(),
                    signal: name.to_string(),
                });
            }
            given.push(name);
            s.insert(&mut data, s.to_raw(&m.name, value)?);
        }
        CanFrame::new(m.id, m.extended, &data[..usize::from(m.len)]).map_err(|source| CodecError::Frame {
            message: m.name.clone(),
            source,
        })
    }

    /// Encodes physical values of `message`'s signals; signals not given are
    /// raw 0. Refuses (never wraps or clamps) values that do not fit.
    pub fn encode(&self, message: &str, values: &[(&str, f64)]) -> Result<CanFrame, CodecError> {
        let m = self.supported(message)?;
        self.encode_def(m, values)
    }

    /// Decodes a frame into its message's physical values.
    pub fn decode(&self, frame: &CanFrame) -> Result<Decoded, CodecError> {
        let m = self.frame_message(frame)?;
        Ok(Decoded {
            message: m.name.clone(),
            signals: m
                .signals
                .iter()
                .map(|s| (s.name.clone(), s.to_physical(s.extract(&frame.data))))
                .collect(),
        })
    }

    fn frame_message(&self, frame: &CanFrame) -> Result<&MessageDef, CodecError> {
        let m = self
            .message_by_id(frame.id, frame.extended)
            .ok_or(CodecError::UnknownId {
                id: frame.id,
                extended: frame.extended,
            })?;
        m.check_supported()?;
        if frame.len < m.len {
            return Err(CodecError::ShortFrame {
                message: m.name.clone(),
                id: frame.id,
                len: frame.len,
                need: m.len,
            });
        }
        Ok(m)
    }

    /// Encodes like [`Database::encode`], then sets the message's `*_ALIVE`
    /// counter to `alive` modulo its range (16 for the Movebox's 4 bits) and
    /// its `*_CHECKSUM` byte per [`movebox_checksum`]. `values` must not name
    /// those two signals.
    pub fn encode_with_integrity(
        &self,
        message: &str,
        values: &[(&str, f64)],
        alive: u8,
    ) -> Result<CanFrame, CodecError> {
        let m = self.supported(message)?;
        let (alive_sig, checksum_sig) = m.integrity_signals()?;
        if let Some(&(name, _)) = values
            .iter()
            .find(|(n, _)| *n == alive_sig.name || *n == checksum_sig.name)
        {
            return Err(CodecError::Reserved {
                message: m.name.clone(),
                signal: name.to_string(),
            });
        }
        let mut frame = self.encode_def(m, values)?;
        alive_sig.insert(&mut frame.data, u64::from(alive) & alive_sig.mask());
        let sum = movebox_checksum(frame.id, &frame.data, frame.len);
        checksum_sig.insert(&mut frame.data, u64::from(sum));
        Ok(frame)
    }

    /// Checks a received frame's checksum and returns its alive counter.
    /// Whether the counter advanced is the receiver's business.
    pub fn check_integrity(&self, frame: &CanFrame) -> Result<u8, IntegrityError> {
        let m = self.frame_message(frame)?;
        let (alive_sig, checksum_sig) = m.integrity_signals()?;
        let expected = movebox_checksum(frame.id, &frame.data, frame.len);
        let found = checksum_sig.extract(&frame.data) as u8;
        if found != expected {
            return Err(IntegrityError::BadChecksum {
                message: m.name.clone(),
                id: frame.id,
                expected,
                found,
            });
        }
        Ok(alive_sig.extract(&frame.data) as u8)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn movebox_path() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dbc/movebox.dbc")
    }

    fn movebox() -> Database {
        Database::load(&movebox_path()).expect("load config/dbc/movebox.dbc")
    }

    const COMMANDS: [(&str, u32, u64); 3] = [
        ("MB_STEER_CMD", 0x100, 10),
        ("MB_LONG_CMD", 0x101, 10),
        ("MB_BODY_CMD", 0x102, 100),
    ];
    const STATUS: [(&str, u32); 4] = [
        ("MB_STATUS", 0x200),
        ("MB_STEER_STATUS", 0x201),
        ("MB_WHEEL_SPEEDS", 0x202),
        ("MB_MOTION_STATUS", 0x203),
    ];

    #[test]
    fn movebox_dbc_has_the_protocol_messages() {
        let db = movebox();
        assert_eq!(db.nodes(), ["TANDEM", "MOVEBOX"]);
        assert_eq!(db.messages().len(), 8);
        // Simulation only: the emulated safety driver (vehicle/dbw/src/ecu.rs).
        let sim = db.message("SIM_DRIVER_INPUT").unwrap();
        assert_eq!((sim.id, sim.len, sim.sender.as_deref()), (0x300, 8, None));
        assert!(sim.comment.as_deref().unwrap().starts_with("Simulation only"));
        for (name, id, cycle) in COMMANDS {
            let m = db.message(name).unwrap();
            assert_eq!((m.id, m.extended, m.len), (id, false, 8), "{name}");
            assert_eq!(m.sender.as_deref(), Some("TANDEM"));
            assert_eq!(m.cycle_time_ms, Some(cycle), "{name}");
            assert!(m.comment.is_some(), "{name} has no CM_ comment");
            assert_eq!(db.message_by_id(id, false).unwrap().name, name);
        }
        for (name, id) in STATUS {
            let m = db.message(name).unwrap();
            assert_eq!((m.id, m.extended, m.len), (id, false, 8), "{name}");
            assert_eq!(m.sender.as_deref(), Some("MOVEBOX"));
            assert_eq!(m.cycle_time_ms, Some(10), "{name}");
        }
        let long = db.message("MB_LONG_CMD").unwrap();
        let gear = long.signal("GEAR_REQUEST").unwrap();
        assert_eq!(gear.choices.len(), 5);
        assert_eq!(gear.choices[4], (4, "DRIVE".to_string()));
        assert_eq!(long.signal("ACCEL_TARGET").unwrap().unit, "m/s^2");
        let status = db.message("MB_STATUS").unwrap();
        assert_eq!(status.signal("CONTROL_MODE").unwrap().choices[3].1, "SAFE_STATE");
        assert!(db.message_by_id(0x100, true).is_none());
    }

    #[test]
    fn movebox_dbc_layout_is_intel_documented_and_without_overlaps() {
        let db = movebox();
        for m in db.messages() {
            assert_eq!(m.unsupported, None, "{}", m.name);
            assert_eq!(m.overlapping_signals(), Vec::<(String, String)>::new(), "{}", m.name);
            let (alive, checksum) = m.integrity_signals().unwrap();
            assert_eq!(
                (alive.start_bit, alive.size, alive.signed),
                (52, 4, false),
                "{}",
                m.name
            );
            assert_eq!((checksum.start_bit, checksum.size), (56, 8), "{}", m.name);
            assert!(checksum
                .comment
                .as_deref()
                .unwrap()
                .contains("(id & 0xFF) + (id >> 8) + len"));
            let prefix = alive.name.trim_end_matches("_ALIVE");
            assert_eq!(checksum.name, format!("{prefix}_CHECKSUM"));
            for s in &m.signals {
                assert!(s.little_endian, "{}.{} is Motorola", m.name, s.name);
                assert!(s.min < s.max, "{}.{} has no range", m.name, s.name);
                assert!(s.comment.is_some(), "{}.{} has no CM_ comment", m.name, s.name);
                // The DBC range must be representable in the signal's bits.
                let (lo, hi) = s.raw_bounds();
                assert!(s.min >= lo * s.factor + s.offset - 1e-9, "{}.{}", m.name, s.name);
                assert!(s.max <= hi * s.factor + s.offset + 1e-9, "{}.{}", m.name, s.name);
            }
        }
    }

    #[test]
    fn overlap_detection_finds_shared_bits() {
        let text = "BO_ 1 M: 8 X\n SG_ A : 0|8@1+ (1,0) [0|0] \"\" X\n SG_ B : 7|4@1+ (1,0) [0|0] \"\" X\n SG_ C : 7|8@0+ (1,0) [0|0] \"\" X\n SG_ D : 15|8@0+ (1,0) [0|0] \"\" X\n";
        let db = Database::parse(text, Path::new("t.dbc")).unwrap();
        let o = db.message("M").unwrap().overlapping_signals();
        let names: Vec<String> = o.iter().map(|(a, b)| format!("{a}{b}")).collect();
        // A = byte 0, B = bits 7..10, C = byte 0 (Motorola), D = byte 1.
        assert_eq!(names, ["AB", "AC", "BC", "BD"]);
    }

    fn assert_close(m: &str, s: &SignalDef, want: f64, got: f64) {
        assert!(
            (want - got).abs() <= s.step() / 2.0 + 1e-12,
            "{m}.{}: encoded {want}, decoded {got}",
            s.name
        );
    }

    #[test]
    fn movebox_round_trip_every_signal_at_min_max_and_zero() {
        let db = movebox();
        let mut checked = 0;
        for m in db.messages() {
            for s in &m.signals {
                for v in [s.min, s.max, 0.0] {
                    let frame = db.encode(&m.name, &[(&s.name, v)]).unwrap();
                    assert_eq!(frame.len, 8);
                    let d = db.decode(&frame).unwrap();
                    assert_eq!(d.message, m.name);
                    assert_close(&m.name, s, v, d.get(&s.name).unwrap());
                    for (other, value) in &d.signals {
                        if *other != s.name {
                            assert_eq!(*value, 0.0, "{}.{other} disturbed by {}", m.name, s.name);
                        }
                    }
                    checked += 1;
                }
            }
            // All signals at once, at min and at max.
            let picks: [fn(&SignalDef) -> f64; 2] = [|s| s.min, |s| s.max];
            for pick in picks {
                let values: Vec<(&str, f64)> = m.signals.iter().map(|s| (s.name.as_str(), pick(s))).collect();
                let d = db.decode(&db.encode(&m.name, &values).unwrap()).unwrap();
                assert_eq!(d.signals.len(), m.signals.len());
                for (s, (name, got)) in m.signals.iter().zip(&d.signals) {
                    assert_eq!(&s.name, name, "DBC order");
                    assert_close(&m.name, s, pick(s), *got);
                }
            }
        }
        assert_eq!(checked, 3 * 49);
    }

    #[test]
    fn movebox_known_encoding() {
        let db = movebox();
        let f = db
            .encode(
                "MB_STEER_CMD",
                &[
                    ("STEER_ENABLE", 1.0),
                    ("STEER_ANGLE_TARGET", -0.5),
                    ("STEER_RATE_LIMIT", 1.0),
                ],
            )
            .unwrap();
        // -0.5 / 0.0005 = -1000 = 0xFC18; 1.0 / 0.002 = 500 = 0x1F4.
        assert_eq!(f.to_string(), "100#0118FCF401000000");
        let f = db.encode("MB_WHEEL_SPEEDS", &[("WHEEL_SPEED_FR", 81.91)]).unwrap();
        // 8191 << 13.
        assert_eq!(f.data, (8191u64 << 13).to_le_bytes());
    }

    #[test]
    fn movebox_encode_refuses_out_of_range_and_non_finite() {
        let db = movebox();
        let cases: [(&str, &str, f64); 8] = [
            ("MB_STEER_CMD", "STEER_ANGLE_TARGET", 10.001),
            ("MB_STEER_CMD", "STEER_ANGLE_TARGET", -10.5),
            ("MB_STEER_CMD", "STEER_RATE_LIMIT", -0.002),
            ("MB_LONG_CMD", "THROTTLE", 100.5),
            ("MB_LONG_CMD", "GEAR_REQUEST", 5.0),
            ("MB_LONG_CMD", "BRAKE", -1.0),
            ("MB_WHEEL_SPEEDS", "WHEEL_SPEED_RR", 82.0),
            ("MB_MOTION_STATUS", "YAW_RATE", 3.0001),
        ];
        for (m, s, v) in cases {
            match db.encode(m, &[(s, v)]) {
                Err(CodecError::OutOfRange {
                    message, signal, value, ..
                }) => {
                    assert_eq!((message.as_str(), signal.as_str(), value), (m, s, v));
                    let text = db.encode(m, &[(s, v)]).unwrap_err().to_string();
                    assert!(text.contains(m) && text.contains(s), "{text}");
                }
                other => panic!("{m}.{s} = {v}: {other:?}"),
            }
        }
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(matches!(
                db.encode("MB_LONG_CMD", &[("ACCEL_TARGET", v)]),
                Err(CodecError::NotFinite { .. })
            ));
        }
        assert!(matches!(db.encode("MB_NOPE", &[]), Err(CodecError::UnknownMessage(_))));
        assert!(matches!(
            db.encode("MB_LONG_CMD", &[("STEER_ENABLE", 1.0)]),
            Err(CodecError::UnknownSignal { .. })
        ));
        assert!(matches!(
            db.encode("MB_LONG_CMD", &[("BRAKE", 1.0), ("BRAKE", 2.0)]),
            Err(CodecError::DuplicateSignal { .. })
        ));
    }

    #[test]
    fn dbc_encode_refuses_values_that_do_not_fit_the_bits() {
        // No DBC range ([0|0]): only the bits limit.
        let text = "BO_ 16 M: 2 X\n SG_ U : 0|4@1+ (1,0) [0|0] \"\" X\n SG_ S : 4|4@1- (0.5,0) [0|0] \"\" X\n";
        let db = Database::parse(text, Path::new("bits.dbc")).unwrap();
        assert!(db.encode("M", &[("U", 15.0)]).is_ok());
        assert!(matches!(
            db.encode("M", &[("U", 16.0)]),
            Err(CodecError::NotRepresentable {
                bits: 4,
                signed: false,
                ..
            })
        ));
        assert!(matches!(
            db.encode("M", &[("U", -1.0)]),
            Err(CodecError::NotRepresentable { .. })
        ));
        // Signed 4 bits at 0.5: -4.0 ..= 3.5.
        let f = db.encode("M", &[("S", -4.0)]).unwrap();
        assert_eq!(f.data[0], 0x80);
        assert_eq!(db.decode(&f).unwrap().get("S"), Some(-4.0));
        assert!(db.encode("M", &[("S", 3.5)]).is_ok());
        assert!(matches!(
            db.encode("M", &[("S", 3.9)]),
            Err(CodecError::NotRepresentable { .. })
        ));
        assert!(matches!(
            db.encode("M", &[("S", -4.3)]),
            Err(CodecError::NotRepresentable { .. })
        ));
        assert_eq!(db.message("M").unwrap().len, 2);
    }

    #[test]
    fn dbc_decode_refuses_unknown_ids_and_short_frames() {
        let db = movebox();
        let f = CanFrame::new(0x3FF, false, &[0; 8]).unwrap();
        assert_eq!(
            db.decode(&f),
            Err(CodecError::UnknownId {
                id: 0x3FF,
                extended: false
            })
        );
        let f = CanFrame::new(0x100, true, &[0; 8]).unwrap();
        assert!(matches!(
            db.decode(&f),
            Err(CodecError::UnknownId { extended: true, .. })
        ));
        let f = CanFrame::new(0x201, false, &[0; 7]).unwrap();
        assert!(matches!(
            db.decode(&f),
            Err(CodecError::ShortFrame { len: 7, need: 8, .. })
        ));
    }

    /// A Motorola frame computed by hand.
    #[test]
    fn dbc_motorola_decode_of_a_hand_computed_frame() {
        let text = r#"
BO_ 496 MOTO: 8 ECU
 SG_ A : 7|8@0+ (1,0) [0|0] "" Vector__XXX
 SG_ B : 11|12@0- (0.1,0) [0|0] "" Vector__XXX
 SG_ C : 39|16@0+ (0.01,-100) [0|0] "km/h" Vector__XXX
 SG_ D : 50|3@0+ (1,0) [0|0] "" Vector__XXX
 SG_ E : 63|1@0+ (1,0) [0|0] "" Vector__XXX
"#;
        let db = Database::parse(text, Path::new("moto.dbc")).unwrap();
        let m = db.message("MOTO").unwrap();
        assert_eq!(m.overlapping_signals(), Vec::<(String, String)>::new());
        // A: byte 0 = 0xA5.
        // B: MSB at bit 11 (byte 1, bit 3): byte 1 bits 3..0 are the top 4
        //    bits, byte 2 the low 8. Raw 0xC38 (12-bit) = -968 -> -96.8.
        // C: MSB at bit 39 (byte 4, bit 7): big-endian u16 in bytes 4..5,
        //    0x2710 = 10000 -> 10000 * 0.01 - 100 = 0.
        // D: MSB at bit 50 (byte 6, bit 2): bits 2..0 of byte 6 = 0b101 = 5.
        // E: bit 63 = byte 7, bit 7.
        let data = [0xA5, 0xFC, 0x38, 0x00, 0x27, 0x10, 0x05, 0x80];
        let f = CanFrame::new(496, false, &data).unwrap();
        let d = db.decode(&f).unwrap();
        assert_eq!(d.get("A"), Some(165.0));
        assert!((d.get("B").unwrap() - -96.8).abs() < 1e-9, "{:?}", d.get("B"));
        assert_eq!(d.get("C"), Some(0.0));
        assert_eq!(d.get("D"), Some(5.0));
        assert_eq!(d.get("E"), Some(1.0));
        // Re-encoding gives the same bytes but byte 1's top nibble (no signal's).
        let f2 = db
            .encode(
                "MOTO",
                &[("A", 165.0), ("B", -96.8), ("C", 0.0), ("D", 5.0), ("E", 1.0)],
            )
            .unwrap();
        assert_eq!(f2.data, [0xA5, 0x0C, 0x38, 0x00, 0x27, 0x10, 0x05, 0x80]);
        // A signal crossing three bytes: MSB at bit 0 (byte 0 bit 0), 12 bits
        // -> byte 0 bit 0, byte 1 all, byte 2 bits 7..5.
        let db = Database::parse(
            "BO_ 1 T: 3 X\n SG_ T : 0|12@0- (1,0) [0|0] \"\" X\n",
            Path::new("three.dbc"),
        )
        .unwrap();
        let f = CanFrame::new(1, false, &[0x01, 0x23, 0x40]).unwrap();
        // Bits: 1 | 0010 0011 | 010 = 0b1_0010_0011_010 = 0x91A, signed: 0x91A - 0x1000 = -1766.
        assert_eq!(db.decode(&f).unwrap().get("T"), Some(-1766.0));
        assert_eq!(db.encode("T", &[("T", -1766.0)]).unwrap().payload(), [0x01, 0x23, 0x40]);
    }

    #[test]
    fn checksum_matches_the_documented_algorithm() {
        // (0x00 + 0x01 + 8 + 1+2+3+4+5+6+7) mod 256 = 37; byte 7 excluded.
        assert_eq!(movebox_checksum(0x100, &[1, 2, 3, 4, 5, 6, 7, 0xEE], 8), 37);
        // 0x203: 0x03 + 0x02 + 8 + 7 * 0xFF = 1798 -> 0x06.
        assert_eq!(movebox_checksum(0x203, &[0xFF; 8], 8), 0x06);
        // 0xFF + 0x07 = 262 -> 6.
        assert_eq!(movebox_checksum(0x7FF, &[0; 8], 0), 6);
    }

    #[test]
    fn movebox_checksum_and_alive_round_trip() {
        let db = movebox();
        for (name, _, _) in COMMANDS {
            for alive in [0u8, 1, 15, 16, 17, 255] {
                let f = db.encode_with_integrity(name, &[], alive).unwrap();
                assert_eq!(db.check_integrity(&f), Ok(alive % 16), "{name}");
                assert_eq!(f.data[7], movebox_checksum(f.id, &f.data, 8));
            }
        }
        let f = db
            .encode_with_integrity("MB_LONG_CMD", &[("LONG_ENABLE", 1.0), ("ACCEL_TARGET", -3.5)], 7)
            .unwrap();
        let d = db.decode(&f).unwrap();
        assert_eq!(d.get("LONG_ALIVE"), Some(7.0));
        assert_eq!(d.get("LONG_CHECKSUM"), Some(f64::from(f.data[7])));
        assert_eq!(d.get("ACCEL_TARGET"), Some(-3.5));
        // Any flipped bit breaks the checksum.
        for bit in 0..56 {
            let mut bad = f;
            bad.data[bit / 8] ^= 1 << (bit % 8);
            assert!(
                matches!(db.check_integrity(&bad), Err(IntegrityError::BadChecksum { .. })),
                "bit {bit}"
            );
        }
        let mut bad = f;
        bad.data[7] = bad.data[7].wrapping_add(1);
        let err = db.check_integrity(&bad).unwrap_err();
        assert!(err.to_string().contains("MB_LONG_CMD"), "{err}");
        // The caller may not set the integrity signals itself.
        assert!(matches!(
            db.encode_with_integrity("MB_LONG_CMD", &[("LONG_ALIVE", 1.0)], 1),
            Err(CodecError::Reserved { .. })
        ));
        // FAULT_CHECKSUM of MB_STATUS is a fault flag, not the checksum.
        let status = db.message("MB_STATUS").unwrap();
        let (alive, checksum) = status.integrity_signals().unwrap();
        assert_eq!(
            (alive.name.as_str(), checksum.name.as_str()),
            ("STATUS_ALIVE", "STATUS_CHECKSUM")
        );
        let f = db
            .encode_with_integrity("MB_STATUS", &[("FAULT_CHECKSUM", 1.0), ("CONTROL_MODE", 3.0)], 4)
            .unwrap();
        assert_eq!(db.check_integrity(&f), Ok(4));
        assert_eq!(db.decode(&f).unwrap().get("FAULT_CHECKSUM"), Some(1.0));
        // Status frames are checked the same way.
        let f = db
            .encode_with_integrity("MB_WHEEL_SPEEDS", &[("WHEEL_SPEED_RR", 12.34)], 9)
            .unwrap();
        assert_eq!(db.check_integrity(&f), Ok(9));
    }

    #[test]
    fn dbc_unsupported_messages_load_but_refuse_to_encode() {
        let text = r#"
BO_ 1 MUX: 8 X
 SG_ SEL M : 0|8@1+ (1,0) [0|0] "" X
 SG_ V m1 : 8|8@1+ (1,0) [0|0] "" X
BO_ 2 FLT: 8 X
 SG_ F : 0|32@1- (1,0) [0|0] "" X
BO_ 3 FD: 64 X
 SG_ G : 0|8@1+ (1,0) [0|0] "" X
BO_ 1075054137 BADID: 8 X
 SG_ H : 0|8@1+ (1,0) [0|0] "" X
BO_ 4 OUTSIDE: 2 X
 SG_ I : 8|16@1+ (1,0) [0|0] "" X
BO_ 2147483653 EXT: 8 X
 SG_ J : 0|8@1+ (1,0) [0|0] "" X

SIG_VALTYPE_ 2 F : 1;
"#;
        let db = Database::parse(text, Path::new("odd.dbc")).unwrap();
        let reason = |n: &str| db.message(n).unwrap().unsupported.clone();
        assert!(matches!(reason("MUX"), Some(Unsupported::Multiplexed { .. })));
        assert!(matches!(reason("FLT"), Some(Unsupported::FloatSignal { .. })));
        assert_eq!(reason("FD"), Some(Unsupported::CanFd { len: 64 }));
        assert_eq!(reason("BADID"), Some(Unsupported::BadId { raw: 1075054137 }));
        assert!(matches!(reason("OUTSIDE"), Some(Unsupported::OutsideFrame { .. })));
        assert_eq!(reason("EXT"), None);
        let ext = db.message("EXT").unwrap();
        assert_eq!((ext.id, ext.extended), (5, true));
        // The bad id is not found under its truncated value (0x0639).
        assert!(db.message_by_id(1075054137 & 0xFFFF, false).is_none());
        for n in ["MUX", "FLT", "FD", "BADID", "OUTSIDE"] {
            let err = db.encode(n, &[]).unwrap_err();
            assert!(matches!(err, CodecError::Unsupported { .. }), "{n}: {err:?}");
            assert!(err.to_string().contains(n), "{err}");
        }
        let f = CanFrame::new(1, false, &[1, 2, 0, 0, 0, 0, 0, 0]).unwrap();
        assert!(matches!(db.decode(&f), Err(CodecError::Unsupported { .. })));
        let f = db.encode("EXT", &[("J", 7.0)]).unwrap();
        assert!(f.extended);
        assert_eq!(db.decode(&f).unwrap().get("J"), Some(7.0));
        // No integrity signals.
        assert!(matches!(
            db.encode_with_integrity("EXT", &[], 0),
            Err(CodecError::NoIntegrity { .. })
        ));
    }

    #[test]
    fn dbc_load_errors_name_the_file() {
        let missing = Path::new("/nonexistent/dir/none.dbc");
        let err = Database::load(missing).unwrap_err();
        assert!(matches!(err, DbcError::Read { .. }));
        assert!(err.to_string().contains("/nonexistent/dir/none.dbc"), "{err}");
        let err = Database::parse("BO_ what is this", Path::new("broken.dbc")).unwrap_err();
        assert!(matches!(err, DbcError::Parse { .. }), "{err:?}");
        assert!(err.to_string().contains("broken.dbc"), "{err}");
        let dup =
            "BO_ 1 A: 8 X\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" X\nBO_ 1 B: 8 X\n SG_ T : 0|8@1+ (1,0) [0|0] \"\" X\n";
        let err = Database::parse(dup, Path::new("dup.dbc")).unwrap_err();
        assert!(
            err.to_string().contains("dup.dbc") && err.to_string().contains("share id"),
            "{err}"
        );
    }

    /// The real Toyota powertrain DBC (all Motorola), when the shared
    /// reference data is present: it loads, and every supported message
    /// decodes and re-encodes a frame bit for bit on its signals' bits.
    #[test]
    #[cfg_attr(
        not(shared_data),
        ignore = "needs ../shared/data/dbc/toyota_2017_ref_pt.dbc (or $TANDEM_SHARED_DATA)"
    )]
    fn dbc_toyota_reference_loads_and_round_trips() {
        #[cfg(shared_data)]
        let path = PathBuf::from(env!("TANDEM_SHARED_DBC"));
        #[cfg(not(shared_data))]
        let path = PathBuf::from("absent");
        let db = Database::load(&path).unwrap();
        let supported: Vec<&MessageDef> = db.messages().iter().filter(|m| m.unsupported.is_none()).collect();
        let bad_ids = db
            .messages()
            .iter()
            .filter(|m| matches!(m.unsupported, Some(Unsupported::BadId { .. })))
            .count();
        assert_eq!(db.messages().len(), 143);
        assert_eq!((supported.len(), bad_ids), (111, 32));
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for m in supported {
            assert!(m.signals.iter().all(|s| !s.little_endian));
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let f = CanFrame::new(m.id, m.extended, &x.to_le_bytes()[..usize::from(m.len)]).unwrap();
            let d = db.decode(&f).unwrap();
            let values: Vec<(&str, f64)> = d.signals.iter().map(|(n, v)| (n.as_str(), *v)).collect();
            // Overlapping signals would make re-encoding order-dependent.
            if !m.overlapping_signals().is_empty() {
                continue;
            }
            let used = m.signals.iter().fold(0u64, |a, s| a | s.bit_mask());
            let back = db.encode(&m.name, &values).unwrap();
            let word = |d: &[u8; 8]| u64::from_le_bytes(*d) & used;
            assert_eq!(word(&back.data), word(&f.data), "{}", m.name);
        }
    }
}
