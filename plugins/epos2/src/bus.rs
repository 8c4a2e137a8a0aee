//! The CAN bus: a [`CanFrame`] (11-bit id, up to 8 data bytes), the [`CanBus`] trait, and its
//! backends: [`MemBus`] (in memory, several endpoints, every frame seen by every other endpoint),
//! [`SocketCanBus`] (Linux SocketCAN through the `socketcan` crate, also over any socket fd that
//! carries `struct can_frame` records, such as one end of a `UnixDatagram` pair) and
//! [`DatagramBus`] (a `UnixDatagram` carrying `can_frame` records through this crate's own codec).

use std::collections::VecDeque;
use std::fmt;
use std::io;
use std::os::unix::net::UnixDatagram;
use std::sync::{Arc, Mutex};

/// The size of a Linux `struct can_frame`: can_id (u32), len (u8), 3 pad bytes, 8 data bytes.
pub const CAN_FRAME_LEN: usize = 16;
/// `CAN_EFF_FLAG`: the id is a 29-bit extended id (linux/can.h).
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// `CAN_RTR_FLAG`: a remote transmission request (linux/can.h).
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;
/// `CAN_ERR_FLAG`: an error frame (linux/can.h).
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// `CAN_ERR_BUSOFF`: the error class bit of a bus-off error frame (linux/can/error.h).
pub const CAN_ERR_BUSOFF: u32 = 0x0000_0040;

/// A classic CAN data frame with an 11-bit identifier.
#[derive(Clone, Copy, PartialEq, Eq, Default)]
pub struct CanFrame {
    id: u16,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A frame, or `None` when `id` does not fit 11 bits or `data` is longer than 8 bytes.
    pub fn new(id: u16, data: &[u8]) -> Option<CanFrame> {
        if id > 0x7FF || data.len() > 8 {
            return None;
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Some(CanFrame {
            id,
            len: data.len() as u8,
            data: d,
        })
    }

    /// The 11-bit identifier (COB-ID).
    pub fn id(&self) -> u16 {
        self.id
    }

    /// The data bytes (0 to 8).
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// Why a bus call failed.
#[derive(Debug)]
pub enum BusError {
    /// The controller went bus-off: it no longer takes part in bus traffic.
    BusOff,
    /// A record arrived that is not a valid classic CAN frame (counted by the caller, not fatal).
    Malformed(String),
    /// Operating-system I/O failed.
    Io(io::Error),
}

impl fmt::Display for BusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusError::BusOff => write!(f, "CAN controller is bus-off"),
            BusError::Malformed(m) => write!(f, "malformed CAN record: {m}"),
            BusError::Io(e) => write!(f, "CAN I/O: {e}"),
        }
    }
}

impl std::error::Error for BusError {}

/// A CAN bus endpoint. `[servo]`: neither call blocks.
pub trait CanBus: Send {
    /// Queues one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError>;
    /// Takes the next received frame, or `None` when none is waiting; never blocks.
    fn recv(&mut self) -> Result<Option<CanFrame>, BusError>;
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        (**self).send(frame)
    }
    fn recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        (**self).recv()
    }
}

/// Encodes a Linux `struct can_frame` (16 bytes). `id_big_endian` writes can_id in network byte
/// order, as pcap's LINKTYPE_CAN_SOCKETCAN does; the socket itself uses host order (little-endian
/// here).
pub fn encode_can_frame(frame: &CanFrame, id_big_endian: bool) -> [u8; CAN_FRAME_LEN] {
    let mut out = [0u8; CAN_FRAME_LEN];
    let id = u32::from(frame.id);
    out[..4].copy_from_slice(&if id_big_endian {
        id.to_be_bytes()
    } else {
        id.to_le_bytes()
    });
    out[4] = frame.len;
    out[8..16].copy_from_slice(&frame.data);
    out
}

/// Decodes a Linux `struct can_frame`; bus-off error frames become [`BusError::BusOff`], anything
/// else that is not a classic 11-bit data frame [`BusError::Malformed`].
pub fn decode_can_frame(bytes: &[u8], id_big_endian: bool) -> Result<CanFrame, BusError> {
    if bytes.len() != CAN_FRAME_LEN {
        return Err(BusError::Malformed(format!(
            "{} bytes, a can_frame has 16",
            bytes.len()
        )));
    }
    let w = [bytes[0], bytes[1], bytes[2], bytes[3]];
    let word = if id_big_endian {
        u32::from_be_bytes(w)
    } else {
        u32::from_le_bytes(w)
    };
    if word & CAN_ERR_FLAG != 0 {
        return if word & CAN_ERR_BUSOFF != 0 {
            Err(BusError::BusOff)
        } else {
            Err(BusError::Malformed(format!("error frame {word:#010x}")))
        };
    }
    if word & (CAN_EFF_FLAG | CAN_RTR_FLAG) != 0 || word > 0x7FF {
        return Err(BusError::Malformed(format!(
            "not an 11-bit data frame: id word {word:#010x}"
        )));
    }
    let len = bytes[4];
    if len > 8 {
        return Err(BusError::Malformed(format!("length {len} > 8")));
    }
    let f = CanFrame::new(word as u16, &bytes[8..8 + usize::from(len)]);
    f.ok_or_else(|| BusError::Malformed("bad frame".into()))
}

/// One endpoint of an in-memory CAN bus. Every frame sent is delivered to every other endpoint
/// (never back to its sender), in order, as on a real bus.
#[derive(Debug)]
pub struct MemBus {
    hub: Arc<Mutex<Hub>>,
    me: usize,
}

#[derive(Debug, Default)]
struct Hub {
    queues: Vec<VecDeque<CanFrame>>,
    bus_off: bool,
}

impl MemBus {
    /// A new bus with its first endpoint; [`MemBus::endpoint`] adds more.
    pub fn new() -> MemBus {
        let hub = Arc::new(Mutex::new(Hub {
            queues: vec![VecDeque::new()],
            bus_off: false,
        }));
        MemBus { hub, me: 0 }
    }

    /// Adds an endpoint to the same bus: it sees the frames sent from now on.
    pub fn endpoint(&self) -> MemBus {
        let mut h = self.hub.lock().expect("bus lock");
        h.queues.push(VecDeque::new());
        MemBus {
            hub: self.hub.clone(),
            me: h.queues.len() - 1,
        }
    }

    /// Puts every endpoint's controller bus-off (or back on), as after a wiring fault.
    pub fn set_bus_off(&self, off: bool) {
        self.hub.lock().expect("bus lock").bus_off = off;
    }
}

impl Default for MemBus {
    fn default() -> Self {
        MemBus::new()
    }
}

impl CanBus for MemBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let mut h = self.hub.lock().expect("bus lock");
        if h.bus_off {
            return Err(BusError::BusOff);
        }
        for (i, q) in h.queues.iter_mut().enumerate() {
            if i != self.me {
                q.push_back(*frame);
            }
        }
        Ok(())
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        let mut h = self.hub.lock().expect("bus lock");
        if h.bus_off {
            return Err(BusError::BusOff);
        }
        Ok(h.queues[self.me].pop_front())
    }
}

/// A `UnixDatagram` carrying one 16-byte `struct can_frame` per datagram, through this crate's
/// codec ([`encode_can_frame`] / [`decode_can_frame`], host byte order). The peer of a
/// [`SocketCanBus`] made from the other end of the pair.
#[derive(Debug)]
pub struct DatagramBus {
    sock: UnixDatagram,
}

impl DatagramBus {
    /// Wraps a connected datagram socket (set non-blocking here).
    pub fn new(sock: UnixDatagram) -> io::Result<DatagramBus> {
        sock.set_nonblocking(true)?;
        Ok(DatagramBus { sock })
    }

    /// Sends raw bytes as one datagram (tests use it to inject malformed records).
    pub fn send_raw(&self, bytes: &[u8]) -> io::Result<()> {
        self.sock.send(bytes).map(|_| ())
    }
}

impl CanBus for DatagramBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.sock
            .send(&encode_can_frame(frame, false))
            .map(|_| ())
            .map_err(BusError::Io)
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        let mut buf = [0u8; 72];
        match self.sock.recv(&mut buf) {
            Ok(n) => decode_can_frame(&buf[..n], false).map(Some),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(None),
            Err(e) => Err(BusError::Io(e)),
        }
    }
}

/// Linux SocketCAN through the `socketcan` crate's `CanSocket`: a kernel CAN interface
/// ([`SocketCanBus::open`]) or any socket that carries `struct can_frame` records
/// ([`SocketCanBus::from_fd`], e.g. one end of a `UnixDatagram` pair in the tests).
#[cfg(feature = "socketcan")]
#[derive(Debug)]
pub struct SocketCanBus {
    sock: socketcan::CanSocket,
}

#[cfg(feature = "socketcan")]
impl SocketCanBus {
    /// Opens interface `iface` (`can0`), non-blocking, with error frames (bus-off) enabled.
    pub fn open(iface: &str) -> io::Result<SocketCanBus> {
        use socketcan::{Socket, SocketOptions};
        let sock = socketcan::CanSocket::open(iface)?;
        sock.set_nonblocking(true)?;
        sock.set_error_filter_accept_all()?;
        Ok(SocketCanBus { sock })
    }

    /// Wraps an already-open socket fd that carries `struct can_frame` records (set non-blocking).
    pub fn from_fd(fd: std::os::fd::OwnedFd) -> io::Result<SocketCanBus> {
        use socketcan::Socket;
        let sock = socketcan::CanSocket::from(fd);
        sock.set_nonblocking(true)?;
        Ok(SocketCanBus { sock })
    }
}

#[cfg(feature = "socketcan")]
impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        use socketcan::{EmbeddedFrame, Socket, StandardId};
        let id = StandardId::new(frame.id()).ok_or_else(|| BusError::Malformed("id".into()))?;
        let f = socketcan::CanDataFrame::new(id, frame.data())
            .ok_or_else(|| BusError::Malformed("data".into()))?;
        self.sock.write_frame(&f).map_err(BusError::Io)
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        use socketcan::{EmbeddedFrame, Frame, Socket};
        match self.sock.read_frame() {
            Ok(socketcan::CanFrame::Data(d)) => {
                if d.is_extended() {
                    return Err(BusError::Malformed(format!(
                        "extended id {:#x}",
                        d.raw_id()
                    )));
                }
                CanFrame::new(d.raw_id() as u16, d.data())
                    .map(Some)
                    .ok_or_else(|| BusError::Malformed("bad frame".into()))
            }
            Ok(socketcan::CanFrame::Remote(r)) => Err(BusError::Malformed(format!(
                "remote frame {:#x}",
                r.raw_id()
            ))),
            Ok(socketcan::CanFrame::Error(e)) => {
                if e.error_bits() & CAN_ERR_BUSOFF != 0 {
                    Err(BusError::BusOff)
                } else {
                    Err(BusError::Malformed(format!(
                        "error frame {:#x}",
                        e.error_bits()
                    )))
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(None),
            Err(e) => Err(BusError::Io(e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_other_endpoint_sees_every_frame_in_order() {
        let mut a = MemBus::new();
        let mut b = a.endpoint();
        let mut c = a.endpoint();
        a.send(&CanFrame::new(0x181, &[1, 2]).unwrap()).unwrap();
        b.send(&CanFrame::new(0x080, &[]).unwrap()).unwrap();
        assert_eq!(a.recv().unwrap(), CanFrame::new(0x080, &[]));
        assert_eq!(a.recv().unwrap(), None);
        assert_eq!(b.recv().unwrap().unwrap().data(), &[1, 2]);
        assert_eq!(b.recv().unwrap(), None);
        assert_eq!(c.recv().unwrap().unwrap().id(), 0x181);
        assert_eq!(c.recv().unwrap().unwrap().id(), 0x080);
        a.set_bus_off(true);
        assert!(matches!(c.recv(), Err(BusError::BusOff)));
    }

    #[test]
    fn can_frame_codec_is_the_kernel_layout() {
        let f = CanFrame::new(0x601, &[0x40, 0x41, 0x60, 0x00]).unwrap();
        let le = encode_can_frame(&f, false);
        assert_eq!(
            le,
            [
                0x01, 0x06, 0, 0, 4, 0, 0, 0, 0x40, 0x41, 0x60, 0, 0, 0, 0, 0
            ]
        );
        let be = encode_can_frame(&f, true);
        assert_eq!(&be[..4], &[0, 0, 0x06, 0x01]);
        assert_eq!(decode_can_frame(&le, false).unwrap(), f);
        assert_eq!(decode_can_frame(&be, true).unwrap(), f);
        assert!(CanFrame::new(0x800, &[]).is_none());
        assert!(CanFrame::new(1, &[0; 9]).is_none());
        let mut bad = le;
        bad[4] = 9;
        assert!(matches!(
            decode_can_frame(&bad, false),
            Err(BusError::Malformed(_))
        ));
        assert!(matches!(
            decode_can_frame(&le[..5], false),
            Err(BusError::Malformed(_))
        ));
        let busoff = [0x40, 0, 0, 0x20, 8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        assert!(matches!(
            decode_can_frame(&busoff, false),
            Err(BusError::BusOff)
        ));
    }

    #[cfg(feature = "socketcan")]
    #[test]
    fn socketcan_can_socket_carries_can_frames_over_a_unix_datagram_pair() {
        let (a, b) = UnixDatagram::pair().unwrap();
        let mut host = SocketCanBus::from_fd(a.into()).unwrap();
        let peer_raw = b.try_clone().unwrap();
        let mut peer = DatagramBus::new(b).unwrap();
        let f = CanFrame::new(0x201, &[0x0F, 0, 0xE8, 0x03, 0, 0]).unwrap();
        host.send(&f).unwrap();
        // The bytes on the wire are a real struct can_frame.
        let mut raw = [0u8; 32];
        let n = peer_raw.recv(&mut raw).unwrap();
        assert_eq!(n, 16);
        assert_eq!(&raw[..16], &encode_can_frame(&f, false));
        peer.send(&CanFrame::new(0x181, &[0x37, 0x01]).unwrap())
            .unwrap();
        assert_eq!(host.recv().unwrap(), CanFrame::new(0x181, &[0x37, 0x01]));
        assert_eq!(host.recv().unwrap(), None);
    }
}
