//! The Middlebury `.flo` format: "PIEH" as a little-endian f32 (202021.25), width and
//! height as i32, then (u, v) pairs of f32, row by row.

use std::io::{Read, Write};

use super::Flow;

const MAGIC: f32 = 202021.25;
/// Middlebury's marker for an unknown flow value.
pub const UNKNOWN: f32 = 1e9;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("not a .flo file (bad magic number)")]
    Magic,
    #[error("implausible .flo size {0}×{1}")]
    Size(i64, i64),
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

pub fn write(flow: &Flow, out: &mut impl Write) -> std::io::Result<()> {
    let mut bytes = Vec::with_capacity(12 + flow.u.len() * 8);
    bytes.extend_from_slice(&MAGIC.to_le_bytes());
    bytes.extend_from_slice(&(flow.width as i32).to_le_bytes());
    bytes.extend_from_slice(&(flow.height as i32).to_le_bytes());
    for (u, v) in flow.u.iter().zip(&flow.v) {
        bytes.extend_from_slice(&u.to_le_bytes());
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    out.write_all(&bytes)
}

pub fn read(input: &mut impl Read) -> Result<Flow, Error> {
    let mut head = [0u8; 12];
    input.read_exact(&mut head)?;
    let word = |i: usize| [head[i], head[i + 1], head[i + 2], head[i + 3]];
    if f32::from_le_bytes(word(0)) != MAGIC {
        return Err(Error::Magic);
    }
    let (w, h) = (
        i32::from_le_bytes(word(4)) as i64,
        i32::from_le_bytes(word(8)) as i64,
    );
    if !(1..=1 << 15).contains(&w) || !(1..=1 << 15).contains(&h) {
        return Err(Error::Size(w, h));
    }
    let (w, h) = (w as usize, h as usize);
    let mut data = vec![0u8; w * h * 8];
    input.read_exact(&mut data)?;
    let mut flow = Flow::zero(w, h);
    for (i, pair) in data.chunks_exact(8).enumerate() {
        flow.u[i] = f32::from_le_bytes([pair[0], pair[1], pair[2], pair[3]]);
        flow.v[i] = f32::from_le_bytes([pair[4], pair[5], pair[6], pair[7]]);
    }
    Ok(flow)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_layout() {
        let mut flow = Flow::zero(3, 2);
        flow.u[4] = 1.5;
        flow.v[4] = -2.25;
        let mut bytes = Vec::new();
        write(&flow, &mut bytes).unwrap();
        assert_eq!(bytes.len(), 12 + 6 * 8);
        assert_eq!(&bytes[0..4], b"PIEH");
        assert_eq!(read(&mut bytes.as_slice()).unwrap(), flow);
    }

    #[test]
    fn foreign_and_truncated_files_are_errors() {
        assert!(matches!(read(&mut &b"GIF89a......"[..]), Err(Error::Magic)));
        let mut bytes = Vec::new();
        write(&Flow::zero(4, 4), &mut bytes).unwrap();
        assert!(matches!(read(&mut &bytes[..40]), Err(Error::Io(_))));
        let mut huge = b"PIEH".to_vec();
        huge.extend_from_slice(&i32::MAX.to_le_bytes());
        huge.extend_from_slice(&1i32.to_le_bytes());
        assert!(matches!(read(&mut huge.as_slice()), Err(Error::Size(..))));
    }
}
