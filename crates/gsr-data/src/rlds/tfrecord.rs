//! TFRecord framing: each record is `u64 length`, `u32 masked CRC32C of the
//! length`, the data, `u32 masked CRC32C of the data` (little-endian), as
//! TensorFlow writes it. Both checksums are verified.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use crate::error::DataError;

/// Where one record's data lies in its file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct RecordAt {
    /// Byte offset of the data (after the 12-byte header).
    pub offset: u64,
    /// Data length in bytes.
    pub len: u64,
}

/// TensorFlow's checksum: CRC32C rotated right by 15 bits plus a constant.
pub(crate) fn masked_crc(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn corrupt(path: &Path, offset: u64, reason: &str) -> DataError {
    DataError::Corrupt {
        path: path.to_path_buf(),
        reason: format!("TFRecord at byte {offset}: {reason}"),
    }
}

fn io(path: &Path, source: std::io::Error) -> DataError {
    DataError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Reads exactly `buf.len()` bytes; `Ok(false)` at a clean end of file.
fn read_full(reader: &mut impl Read, buf: &mut [u8]) -> std::io::Result<bool> {
    let mut got = 0;
    while got < buf.len() {
        match reader.read(&mut buf[got..])? {
            0 if got == 0 => return Ok(false),
            0 => return Err(std::io::ErrorKind::UnexpectedEof.into()),
            n => got += n,
        }
    }
    Ok(true)
}

/// Visits every record of the file at `path` in order with its place and its
/// data (checksums verified).
pub(crate) fn for_each_record(
    path: &Path,
    mut visit: impl FnMut(RecordAt, &[u8]) -> Result<(), DataError>,
) -> Result<(), DataError> {
    let file = File::open(path).map_err(|e| io(path, e))?;
    let size = file.metadata().map_err(|e| io(path, e))?.len();
    let mut reader = BufReader::new(file);
    let mut offset = 0u64;
    let mut header = [0u8; 12];
    let mut data = Vec::new();
    loop {
        match read_full(&mut reader, &mut header) {
            Ok(true) => {}
            Ok(false) => return Ok(()),
            Err(_) => {
                return Err(corrupt(
                    path,
                    offset,
                    "the file ends inside a record header",
                ));
            }
        }
        let len = u64::from_le_bytes(header[..8].try_into().expect("8 bytes"));
        let len_crc = u32::from_le_bytes(header[8..].try_into().expect("4 bytes"));
        if masked_crc(&header[..8]) != len_crc {
            return Err(corrupt(
                path,
                offset,
                "the length's checksum does not match",
            ));
        }
        if len > size.saturating_sub(offset + 16) {
            return Err(corrupt(
                path,
                offset,
                &format!("a record of {len} bytes does not fit in the file ({size} bytes)"),
            ));
        }
        data.resize(len as usize, 0);
        let mut crc = [0u8; 4];
        let complete =
            read_full(&mut reader, &mut data).and_then(|_| read_full(&mut reader, &mut crc));
        if !matches!(complete, Ok(true)) {
            return Err(corrupt(path, offset, "the file ends inside a record"));
        }
        if masked_crc(&data) != u32::from_le_bytes(crc) {
            return Err(corrupt(path, offset, "the data's checksum does not match"));
        }
        visit(
            RecordAt {
                offset: offset + 12,
                len,
            },
            &data,
        )?;
        offset += 16 + len;
    }
}

/// Reads the data of one record found by [`for_each_record`], checksum verified.
pub(crate) fn read_record(path: &Path, at: RecordAt) -> Result<Vec<u8>, DataError> {
    let mut file = File::open(path).map_err(|e| io(path, e))?;
    file.seek(SeekFrom::Start(at.offset))
        .map_err(|e| io(path, e))?;
    let mut data = vec![0u8; at.len as usize + 4];
    file.read_exact(&mut data).map_err(|e| io(path, e))?;
    let crc = u32::from_le_bytes(data[at.len as usize..].try_into().expect("4 bytes"));
    data.truncate(at.len as usize);
    if masked_crc(&data) != crc {
        return Err(corrupt(
            path,
            at.offset - 12,
            "the data's checksum does not match",
        ));
    }
    Ok(data)
}

/// Writes records in TFRecord framing (test fixtures, and files a user makes).
pub fn write_records<'a>(
    out: &mut impl std::io::Write,
    records: impl IntoIterator<Item = &'a [u8]>,
) -> std::io::Result<()> {
    for data in records {
        let len = (data.len() as u64).to_le_bytes();
        out.write_all(&len)?;
        out.write_all(&masked_crc(&len).to_le_bytes())?;
        out.write_all(data)?;
        out.write_all(&masked_crc(data).to_le_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masked_crc_matches_tensorflow() {
        // CRC32C("123456789") = 0xe3069283 (the standard check value).
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(
            masked_crc(b"123456789"),
            0xe306_9283u32.rotate_right(15).wrapping_add(0xa282_ead8)
        );
    }

    #[test]
    fn records_round_trip_and_damage_is_named() {
        let dir = std::env::temp_dir().join(format!("gsr-tfrecord-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.tfrecord");
        let mut bytes = Vec::new();
        write_records(&mut bytes, [&b"first"[..], &b""[..], &b"third record"[..]]).unwrap();
        std::fs::write(&path, &bytes).unwrap();
        let mut seen = Vec::new();
        for_each_record(&path, |at, data| {
            assert_eq!(read_record(&path, at).unwrap(), data);
            seen.push(data.to_vec());
            Ok(())
        })
        .unwrap();
        assert_eq!(
            seen,
            vec![b"first".to_vec(), vec![], b"third record".to_vec()]
        );
        // A flipped data byte, then a truncated file.
        let mut bad = bytes.clone();
        bad[13] ^= 1;
        std::fs::write(&path, &bad).unwrap();
        let e = for_each_record(&path, |_, _| Ok(()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("byte 0") && e.contains("checksum"), "{e}");
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        let e = for_each_record(&path, |_, _| Ok(()))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("does not fit") || e.contains("ends inside"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
