//! The candump log reader on arbitrary bytes: it must never panic, and every record it
//! accepts must format to a line that parses back to the same record.
#![no_main]

use axlewatch::candump::{format_line, parse_line, LogReader};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    for record in LogReader::new(input, "fuzz") {
        let Ok(record) = record else { break };
        let line = format_line(&record);
        let again = parse_line(&line).expect("a formatted record parses");
        assert_eq!(again, record, "format/parse round trip changed {line:?}");
    }
});
