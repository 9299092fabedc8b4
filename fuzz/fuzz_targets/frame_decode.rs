//! The CAN FD frame decoder on arbitrary identifiers, flags and payloads: it must never
//! panic, and every frame it accepts must survive encode → decode unchanged.
#![no_main]

use axlewatch::protocol::{decode, encode, RawFrame};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    if input.len() < 5 {
        return;
    }
    let id = u32::from_le_bytes([input[0], input[1], input[2], input[3]]);
    let flags = input[4];
    let raw = RawFrame {
        id: id & 0x1FFF_FFFF,
        extended: flags & 1 != 0,
        fd: flags & 2 != 0,
        brs: flags & 4 != 0,
        esi: flags & 8 != 0,
        rtr: flags & 16 != 0,
        data: input[5..].iter().copied().take(64).collect(),
    };
    if let Ok(frame) = decode(&raw) {
        let again = decode(&encode(&frame)).expect("an encoded frame decodes");
        assert_eq!(again, frame, "encode/decode round trip changed the frame");
    }
});
