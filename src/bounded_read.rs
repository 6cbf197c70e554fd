//! Reading a whole input file with a size cap that holds whatever the path is: a regular file
//! over the cap is refused from its length without reading it; a FIFO, `/dev/stdin`, `/dev/zero`
//! or a character device (whose length reads 0) is read up to one byte past the cap and then
//! refused, so no input grows memory without bound. Every loader of outside files uses it.

use std::io::Read;
use std::path::Path;

/// Reads `path` as UTF-8 text of at most `limit` bytes; a file over the cap or not UTF-8 is an
/// [`std::io::Error`] saying so (`InvalidData`), for loaders whose error carries an I/O error.
///
/// # Errors
/// Opening or reading fails, the file is over the cap, or it is not UTF-8.
pub fn read_text_capped(path: &Path, limit: u64) -> std::io::Result<String> {
    let bytes = read_capped(path, limit)?.map_err(|t| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{} bytes, larger than the limit of {limit}", t.size),
        )
    })?;
    String::from_utf8(bytes).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (at byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// A file over its cap: `size` is its length, or for a stream the bytes read before giving up
/// (one more than the cap: "more than").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TooLarge {
    /// Its length in bytes, or, for a stream, the bytes read before stopping.
    pub size: u64,
}

/// The whole content of `path` when it holds at most `limit` bytes; `Ok(Err(TooLarge))` when
/// it holds more.
///
/// # Errors
/// The I/O error of opening or reading it.
pub fn read_capped(path: &Path, limit: u64) -> std::io::Result<Result<Vec<u8>, TooLarge>> {
    let file = std::fs::File::open(path)?;
    let meta = file.metadata()?;
    if meta.is_file() && meta.len() > limit {
        return Ok(Err(TooLarge { size: meta.len() }));
    }
    let hint = if meta.is_file() { meta.len() } else { 0 };
    let mut data = Vec::with_capacity(usize::try_from(hint.min(limit)).unwrap_or(0));
    file.take(limit.saturating_add(1)).read_to_end(&mut data)?;
    let read = data.len() as u64;
    if read > limit {
        return Ok(Err(TooLarge { size: read }));
    }
    Ok(Ok(data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_within_the_cap_is_read_whole_and_one_over_it_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f");
        std::fs::write(&p, b"12345").unwrap();
        assert_eq!(read_capped(&p, 5).unwrap(), Ok(b"12345".to_vec()));
        assert_eq!(read_capped(&p, 4).unwrap(), Err(TooLarge { size: 5 }));
        assert!(read_capped(&dir.path().join("none"), 5).is_err());
    }

    #[test]
    fn an_endless_device_stops_one_byte_past_the_cap() {
        assert_eq!(
            read_capped(Path::new("/dev/zero"), 1000).unwrap(),
            Err(TooLarge { size: 1001 })
        );
    }
}
