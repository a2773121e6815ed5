//! Classic CAN data frames (up to 8 bytes), the unit every bus backend
//! carries.

/// A classic CAN data frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    /// Arbitration id (11-bit standard or 29-bit extended).
    pub id: u32,
    /// Whether `id` is a 29-bit extended id.
    pub extended: bool,
    /// Data length, 0..=8 bytes.
    pub len: u8,
    /// Payload; bytes beyond `len` are zero.
    pub data: [u8; 8],
}

/// A frame that cannot exist on a classic CAN bus.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// More than 8 data bytes.
    #[error("CAN frame of {0} bytes: classic CAN carries at most 8")]
    TooLong(usize),
    /// Id out of range for its format.
    #[error("CAN id {id:#x} does not fit a {bits}-bit id")]
    BadId {
        /// The id.
        id: u32,
        /// 11 or 29.
        bits: u8,
    },
}

impl CanFrame {
    /// A frame with `data` (at most 8 bytes).
    pub fn new(id: u32, extended: bool, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > 8 {
            return Err(FrameError::TooLong(data.len()));
        }
        let bits = if extended { 29 } else { 11 };
        if id >> bits != 0 {
            return Err(FrameError::BadId { id, bits });
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            extended,
            len: data.len() as u8,
            data: d,
        })
    }

    /// The payload bytes.
    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

impl std::fmt::Display for CanFrame {
    /// candump style: `123#DEADBEEF`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.extended {
            write!(f, "{:08X}#", self.id)?;
        } else {
            write!(f, "{:03X}#", self.id)?;
        }
        for b in self.payload() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}
