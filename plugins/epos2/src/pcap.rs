//! A frame trace written as a classic pcap file with link type 227 (LINKTYPE_CAN_SOCKETCAN): each
//! record is a 16-byte `struct can_frame` whose CAN id word is in network byte order, as libpcap
//! writes it and Wireshark's SocketCAN dissector reads it.

use std::io::{self, Write};
use std::time::Instant;

use crate::bus::{BusError, CAN_FRAME_LEN, CanBus, CanFrame, decode_can_frame, encode_can_frame};

/// pcap magic for microsecond time stamps.
pub const PCAP_MAGIC: u32 = 0xa1b2_c3d4;
/// LINKTYPE_CAN_SOCKETCAN.
pub const LINKTYPE_CAN_SOCKETCAN: u32 = 227;

/// Writes the pcap global header: magic, version 2.4, zone 0, sigfigs 0, snaplen, link type 227.
pub fn write_header(w: &mut dyn Write) -> io::Result<()> {
    let mut h = Vec::with_capacity(24);
    h.extend_from_slice(&PCAP_MAGIC.to_le_bytes());
    h.extend_from_slice(&2u16.to_le_bytes());
    h.extend_from_slice(&4u16.to_le_bytes());
    h.extend_from_slice(&0i32.to_le_bytes());
    h.extend_from_slice(&0u32.to_le_bytes());
    h.extend_from_slice(&65535u32.to_le_bytes());
    h.extend_from_slice(&LINKTYPE_CAN_SOCKETCAN.to_le_bytes());
    w.write_all(&h)
}

/// Writes one record: time stamp (s), then the can_frame with its id in network byte order.
pub fn write_record(w: &mut dyn Write, t: f64, f: &CanFrame) -> io::Result<()> {
    let sec = t.max(0.0).floor();
    let usec = ((t.max(0.0) - sec) * 1e6).round().min(999_999.0);
    let mut r = Vec::with_capacity(16 + CAN_FRAME_LEN);
    r.extend_from_slice(&(sec as u32).to_le_bytes());
    r.extend_from_slice(&(usec as u32).to_le_bytes());
    r.extend_from_slice(&(CAN_FRAME_LEN as u32).to_le_bytes());
    r.extend_from_slice(&(CAN_FRAME_LEN as u32).to_le_bytes());
    r.extend_from_slice(&encode_can_frame(f, true));
    w.write_all(&r)
}

/// Parses a pcap file written by [`write_header`] / [`write_record`] (little-endian, link type
/// 227) back into time-stamped frames; an error names what is wrong.
pub fn parse(bytes: &[u8]) -> Result<Vec<(f64, CanFrame)>, String> {
    let u32_at = |o: usize| -> Result<u32, String> {
        bytes
            .get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .ok_or("truncated".to_string())
    };
    if bytes.len() < 24 {
        return Err("shorter than the 24-byte global header".into());
    }
    if u32_at(0)? != PCAP_MAGIC {
        return Err(format!("magic {:#010x}", u32_at(0)?));
    }
    let (major, minor) = (
        u16::from_le_bytes([bytes[4], bytes[5]]),
        u16::from_le_bytes([bytes[6], bytes[7]]),
    );
    if (major, minor) != (2, 4) {
        return Err(format!("version {major}.{minor}"));
    }
    if u32_at(20)? != LINKTYPE_CAN_SOCKETCAN {
        return Err(format!("link type {}", u32_at(20)?));
    }
    let mut out = Vec::new();
    let mut o = 24;
    while o < bytes.len() {
        let (sec, usec, incl, orig) = (
            u32_at(o)?,
            u32_at(o + 4)?,
            u32_at(o + 8)? as usize,
            u32_at(o + 12)?,
        );
        if incl != CAN_FRAME_LEN || orig as usize != incl || usec >= 1_000_000 {
            return Err(format!(
                "record at {o}: incl {incl}, orig {orig}, usec {usec}"
            ));
        }
        let body = bytes.get(o + 16..o + 16 + incl).ok_or("truncated record")?;
        let f = decode_can_frame(body, true).map_err(|e| format!("record at {o}: {e}"))?;
        out.push((f64::from(sec) + f64::from(usec) * 1e-6, f));
        o += 16 + incl;
    }
    Ok(out)
}

/// A bus that notes every frame sent and received, with its time since the trace began, in a
/// buffer reserved up front (`capacity` frames; later frames are counted as dropped).
#[derive(Debug)]
pub struct Traced<B: CanBus> {
    inner: B,
    start: Instant,
    frames: Vec<(f64, CanFrame)>,
    dropped: u64,
}

impl<B: CanBus> Traced<B> {
    /// Traces `inner`, keeping up to `capacity` frames.
    pub fn new(inner: B, capacity: usize) -> Traced<B> {
        Traced {
            inner,
            start: Instant::now(),
            frames: Vec::with_capacity(capacity),
            dropped: 0,
        }
    }

    fn note(&mut self, f: &CanFrame) {
        if self.frames.len() < self.frames.capacity() {
            self.frames.push((self.start.elapsed().as_secs_f64(), *f));
        } else {
            self.dropped += 1;
        }
    }

    /// The frames noted so far.
    pub fn frames(&self) -> &[(f64, CanFrame)] {
        &self.frames
    }

    /// Frames not noted because the buffer was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Writes the trace as pcap.
    pub fn write_pcap(&self, w: &mut dyn Write) -> io::Result<()> {
        write_header(w)?;
        for (t, f) in &self.frames {
            write_record(w, *t, f)?;
        }
        Ok(())
    }

    /// The traced bus.
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }
}

impl<B: CanBus> CanBus for Traced<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.inner.send(frame)?;
        self.note(frame);
        Ok(())
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        let r = self.inner.recv()?;
        if let Some(f) = &r {
            self.note(f);
        }
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_pcap_parses_back_with_the_socketcan_layout() {
        let frames = [
            (0.0, CanFrame::new(0x000, &[0x01, 0x00]).unwrap()),
            (0.001_5, CanFrame::new(0x080, &[]).unwrap()),
            (
                1.25,
                CanFrame::new(0x181, &[0x37, 0x01, 0x10, 0x27, 0, 0, 0xE8, 0x03]).unwrap(),
            ),
        ];
        let mut buf = Vec::new();
        write_header(&mut buf).unwrap();
        for (t, f) in &frames {
            write_record(&mut buf, *t, f).unwrap();
        }
        assert_eq!(buf.len(), 24 + 3 * 32);
        assert_eq!(&buf[..4], &[0xd4, 0xc3, 0xb2, 0xa1]);
        assert_eq!(&buf[20..24], &[227, 0, 0, 0]);
        // The third record's can_id 0x181 is big-endian; len 8 at offset 4 of the frame.
        let rec = 24 + 2 * 32;
        assert_eq!(&buf[rec + 4..rec + 8], &[0x90, 0xd0, 0x03, 0]); // 250000 us = 0x3d090
        assert_eq!(&buf[rec + 16..rec + 24], &[0, 0, 0x01, 0x81, 8, 0, 0, 0]);
        let back = parse(&buf).unwrap();
        assert_eq!(back.len(), 3);
        for ((t0, f0), (t1, f1)) in frames.iter().zip(&back) {
            assert_eq!(f0, f1);
            assert!((t0 - t1).abs() < 1e-6);
        }
        assert!(parse(&buf[..30]).is_err());
    }
}
