//! Frames to and from the kernel's SocketCAN types: the daemon's CAN source receives with
//! them and the simulator's player sends with them, so both convert in one place.

use crate::protocol::RawFrame;
use socketcan::id::FdFlags;
use socketcan::{
    CanAnyFrame, CanDataFrame, CanFdFrame, CanRemoteFrame, EmbeddedFrame, ExtendedId, Frame as _,
    Id, StandardId,
};

/// Converts a frame for the kernel; `None` if it cannot exist on a bus (bad id or length).
pub fn to_socketcan(f: &RawFrame) -> Option<CanAnyFrame> {
    let id: Id = if f.extended {
        ExtendedId::new(f.id)?.into()
    } else {
        StandardId::new(u16::try_from(f.id).ok()?)?.into()
    };
    if f.fd {
        // The kernel would pad other lengths silently; such a frame is not ours to send.
        if !crate::protocol::FD_PAYLOAD_LENGTHS.contains(&f.data.len()) {
            return None;
        }
        let mut flags = FdFlags::empty();
        if f.brs {
            flags |= FdFlags::BRS;
        }
        if f.esi {
            flags |= FdFlags::ESI;
        }
        CanFdFrame::with_flags(id, &f.data, flags).map(CanAnyFrame::Fd)
    } else if f.rtr {
        CanRemoteFrame::new_remote(id, 0).map(CanAnyFrame::Remote)
    } else if f.data.len() <= 8 {
        CanDataFrame::new(id, &f.data).map(CanAnyFrame::Normal)
    } else {
        None
    }
}

/// Converts a received kernel frame; error frames give `Err` with the kernel's error id word.
pub fn from_socketcan(f: &CanAnyFrame) -> Result<RawFrame, u32> {
    let (id, extended, fd, brs, esi, rtr, data) = match f {
        CanAnyFrame::Normal(d) => (
            d.raw_id(),
            d.is_extended(),
            false,
            false,
            false,
            false,
            d.data().to_vec(),
        ),
        CanAnyFrame::Remote(r) => (
            r.raw_id(),
            r.is_extended(),
            false,
            false,
            false,
            true,
            Vec::new(),
        ),
        CanAnyFrame::Fd(d) => (
            d.raw_id(),
            d.is_extended(),
            true,
            d.is_brs(),
            d.is_esi(),
            false,
            d.data().to_vec(),
        ),
        CanAnyFrame::Error(e) => return Err(e.id_word()),
    };
    Ok(RawFrame {
        id,
        extended,
        fd,
        brs,
        esi,
        rtr,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_survive_the_trip_through_socketcan_types() {
        for f in [
            RawFrame::fd(0x100, (0..64).collect()),
            RawFrame {
                esi: true,
                brs: false,
                ..RawFrame::fd(0x200, vec![1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12])
            },
            RawFrame {
                id: 0x1234_5678,
                extended: true,
                fd: false,
                brs: false,
                esi: false,
                rtr: false,
                data: vec![0xAB; 8],
            },
        ] {
            let k = to_socketcan(&f).expect("valid frame");
            assert_eq!(from_socketcan(&k).unwrap(), f);
        }
        assert!(to_socketcan(&RawFrame::fd(0x800, vec![])).is_none());
        assert!(to_socketcan(&RawFrame::fd(0x100, vec![0; 13])).is_none());
    }
}
