//! A timestamp drawn into the picture, so glass-to-glass latency survives
//! encoding, packet loss and decoding.
//!
//! The code is two rows of [`BLOCKS_PER_ROW`] square blocks across the top of
//! the frame, each block black (0) or white (1): 80 bits carrying the capture
//! time (microseconds since the Unix epoch, modulo 2⁴⁴, about 203 days), a
//! frame sequence number, the camera index (0–15) and a CRC-16, so a picture
//! mangled by loss is almost never misread as a valid stamp (1 in 65 536). Blocks are `width / 40` pixels wide
//! (16 px at 640), large enough that a starved H.264 or VP8 encoder keeps the
//! centre of each block on the right side of mid-grey; the reader samples only
//! the centre half of each block.
use thiserror::Error;

/// Blocks per row of the code.
pub const BLOCKS_PER_ROW: usize = 40;
/// Rows of blocks.
pub const ROWS: usize = 2;
const BITS: usize = BLOCKS_PER_ROW * ROWS;
const TIME_BITS: u32 = 44;
/// Cameras the code can name.
pub const MAX_CAMERAS: usize = 16;
/// Smallest block that survives encoding at the bitrate floor.
const MIN_BLOCK_PX: usize = 4;
/// Limited-range video black and white: what a decoder returns for the code.
const BLACK: u8 = 16;
const WHITE: u8 = 235;

/// What one frame carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelStamp {
    /// Capture time, microseconds since the Unix epoch (only the low 44 bits
    /// travel; [`PixelStamp::capture_us_near`] restores the rest).
    pub capture_us: u64,
    /// Frame sequence number of this camera, wrapping.
    pub seq: u16,
    /// Camera index within the vehicle's rig (0–15; higher bits are dropped).
    pub camera: u8,
}

impl PixelStamp {
    /// The full capture time closest to `now_us` whose low 44 bits are those
    /// that were read.
    pub fn capture_us_near(&self, now_us: u64) -> u64 {
        let m = 1u64 << TIME_BITS;
        let low = self.capture_us & (m - 1);
        let base = now_us & !(m - 1);
        [base.wrapping_sub(m), base, base.wrapping_add(m)]
            .into_iter()
            .map(|b| b.wrapping_add(low))
            .min_by_key(|c| c.abs_diff(now_us))
            .unwrap_or(low)
    }
}

/// Why a code could not be drawn or read.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum PixelCodeError {
    /// The frame is too small for the code.
    #[error("frame {width}x{height} is too small for the pixel code (needs width >= {min_width}, height >= 2 blocks)")]
    TooSmall {
        /// Frame width, px.
        width: usize,
        /// Frame height, px.
        height: usize,
        /// Smallest width, px.
        min_width: usize,
    },
    /// The buffer is shorter than `stride * height`.
    #[error("buffer of {got} bytes is shorter than stride {stride} x height {height}")]
    ShortBuffer {
        /// Bytes given.
        got: usize,
        /// Row stride, bytes.
        stride: usize,
        /// Rows.
        height: usize,
    },
    /// The blocks were read but their checksum does not match.
    #[error("pixel code checksum mismatch")]
    Checksum,
}

/// Block edge length for a frame `width` pixels wide.
pub fn block_px(width: usize) -> usize {
    width / BLOCKS_PER_ROW
}

/// Rows at the top of the frame the code occupies.
pub fn code_height_px(width: usize) -> usize {
    ROWS * block_px(width)
}

fn check(len: usize, width: usize, height: usize, stride: usize) -> Result<usize, PixelCodeError> {
    let b = block_px(width);
    if b < MIN_BLOCK_PX || height < ROWS * b {
        return Err(PixelCodeError::TooSmall {
            width,
            height,
            min_width: MIN_BLOCK_PX * BLOCKS_PER_ROW,
        });
    }
    if stride < width * 3 || len < stride * height {
        return Err(PixelCodeError::ShortBuffer {
            got: len,
            stride,
            height,
        });
    }
    Ok(b)
}

/// CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF) over the payload bytes.
fn crc16(bytes: &[u8]) -> u16 {
    let mut crc = 0xFFFFu16;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// 64 payload bits: time (44) | seq (16) | camera (4); then the CRC-16.
fn payload(stamp: &PixelStamp) -> [u8; BITS / 8] {
    let mut p = [0u8; BITS / 8];
    let t = stamp.capture_us & ((1u64 << TIME_BITS) - 1);
    let word = (t << 20) | (u64::from(stamp.seq) << 4) | u64::from(stamp.camera & 0x0F);
    p[..8].copy_from_slice(&word.to_be_bytes());
    let crc = crc16(&p[..8]);
    p[8..].copy_from_slice(&crc.to_be_bytes());
    p
}

/// Draws `stamp` over the top rows of a packed RGB24 frame (`stride` bytes
/// per row).
pub fn stamp_rgb(
    frame: &mut [u8],
    width: usize,
    height: usize,
    stride: usize,
    stamp: &PixelStamp,
) -> Result<(), PixelCodeError> {
    let b = check(frame.len(), width, height, stride)?;
    let p = payload(stamp);
    for bit in 0..BITS {
        let on = p[bit / 8] & (0x80 >> (bit % 8)) != 0;
        let v = if on { WHITE } else { BLACK };
        let (bx, by) = (bit % BLOCKS_PER_ROW, bit / BLOCKS_PER_ROW);
        for y in by * b..(by + 1) * b {
            let row = &mut frame[y * stride..y * stride + width * 3];
            row[bx * b * 3..(bx + 1) * b * 3].fill(v);
        }
    }
    Ok(())
}

/// Reads the stamp back from a packed RGB24 frame (`stride` bytes per row).
pub fn read_rgb(frame: &[u8], width: usize, height: usize, stride: usize) -> Result<PixelStamp, PixelCodeError> {
    let b = check(frame.len(), width, height, stride)?;
    let mut p = [0u8; BITS / 8];
    // The centre half of each block: ringing at the block edges stays out.
    let (lo, hi) = (b / 4, b - b / 4);
    for bit in 0..BITS {
        let (bx, by) = (bit % BLOCKS_PER_ROW, bit / BLOCKS_PER_ROW);
        let (mut sum, mut n) = (0u32, 0u32);
        for y in by * b + lo..by * b + hi {
            for x in bx * b + lo..bx * b + hi {
                let i = y * stride + x * 3;
                sum += frame[i] as u32 + 2 * frame[i + 1] as u32 + frame[i + 2] as u32;
                n += 4;
            }
        }
        if sum > 128 * n {
            p[bit / 8] |= 0x80 >> (bit % 8);
        }
    }
    if crc16(&p[..8]).to_be_bytes() != [p[8], p[9]] {
        return Err(PixelCodeError::Checksum);
    }
    let mut w = [0u8; 8];
    w.copy_from_slice(&p[..8]);
    let word = u64::from_be_bytes(w);
    Ok(PixelStamp {
        capture_us: word >> 20,
        seq: ((word >> 4) & 0xFFFF) as u16,
        camera: (word & 0x0F) as u8,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: usize, h: usize, fill: u8) -> Vec<u8> {
        vec![fill; w * h * 3]
    }

    #[test]
    fn round_trip_over_any_background() {
        let s = PixelStamp {
            capture_us: 1_796_000_000_123_456,
            seq: 65_535,
            camera: 2,
        };
        for fill in [0u8, 128, 255] {
            let mut f = frame(640, 360, fill);
            stamp_rgb(&mut f, 640, 360, 640 * 3, &s).unwrap();
            let r = read_rgb(&f, 640, 360, 640 * 3).unwrap();
            assert_eq!(r.seq, s.seq);
            assert_eq!(r.camera, 2);
            assert_eq!(r.capture_us_near(s.capture_us + 50_000), s.capture_us);
        }
    }

    #[test]
    fn survives_noise_and_blur_at_block_edges() {
        let s = PixelStamp {
            capture_us: 42,
            seq: 7,
            camera: 0,
        };
        let (w, h) = (320, 180);
        let mut f = frame(w, h, 90);
        stamp_rgb(&mut f, w, h, w * 3, &s).unwrap();
        // Compression-like damage: ±60 on every pixel, edges smeared to grey.
        let b = block_px(w);
        for (i, px) in f.iter_mut().enumerate() {
            let x = (i / 3) % w;
            let noise = ((i * 2_654_435_761) % 121) as i32 - 60;
            let mut v = *px as i32 + noise;
            if x % b == 0 {
                v = 128;
            }
            *px = v.clamp(0, 255) as u8;
        }
        assert_eq!(read_rgb(&f, w, h, w * 3).unwrap(), s);
    }

    #[test]
    fn padded_stride_is_honoured() {
        let (w, h, stride) = (200, 40, 200 * 3 + 8);
        let mut f = vec![50u8; stride * h];
        let s = PixelStamp {
            capture_us: 9,
            seq: 1,
            camera: 1,
        };
        stamp_rgb(&mut f, w, h, stride, &s).unwrap();
        assert_eq!(read_rgb(&f, w, h, stride).unwrap(), s);
    }

    #[test]
    fn garbage_and_bad_sizes_are_errors() {
        let f = frame(640, 360, 200);
        // All-white blocks: payload 0xff.., whose CRC-16 is not 0xffff.
        assert_eq!(read_rgb(&f, 640, 360, 640 * 3), Err(PixelCodeError::Checksum));
        assert!(matches!(
            read_rgb(&f, 100, 360, 300),
            Err(PixelCodeError::TooSmall { .. })
        ));
        assert!(matches!(
            read_rgb(&f[..1000], 640, 360, 640 * 3),
            Err(PixelCodeError::ShortBuffer { .. })
        ));
    }

    #[test]
    fn wrap_of_44_bits_is_undone() {
        let m = 1u64 << 44;
        let s = PixelStamp {
            capture_us: m - 10,
            seq: 0,
            camera: 0,
        };
        // Read just after the receiver's clock wrapped past a 2^44 boundary.
        assert_eq!(s.capture_us_near(3 * m + 5), 3 * m - 10);
    }
}
