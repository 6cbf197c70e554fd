//! `sim::avi::read_index` on arbitrary bytes (an `std::io::Cursor`): never panics, and every
//! frame it returns lies inside the input and starts with the JPEG SOI marker it checked.
//! There is no pure "frame bytes by index" function in the crate (`vision::annotate` seeks to
//! `offset` and reads `len` bytes itself); this does the same slice and checks it.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(frames) = tagsight::sim::avi::read_index(&mut std::io::Cursor::new(data)) else {
        return;
    };
    // Each idx1 entry is 16 bytes of the input, and yields at most one frame.
    assert!(frames.len() <= data.len() / 16);
    for f in &frames {
        let start = usize::try_from(f.offset).expect("offset inside a slice fits usize");
        let end = start
            .checked_add(f.len as usize)
            .expect("offset + len overflows");
        let jpeg = data.get(start..end).expect("frame outside the input");
        assert!(
            jpeg.len() >= 2 && jpeg[..2] == [0xFF, 0xD8],
            "frame is not a JPEG"
        );
        // The chunk header (`00dc`, size) precedes the JPEG bytes.
        assert!(start >= 8 && &data[start - 8..start - 4] == b"00dc");
        assert_eq!(
            u32::from_le_bytes(data[start - 4..start].try_into().unwrap()),
            f.len
        );
    }
});
