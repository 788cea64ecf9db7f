//! A CAN-FD bus through Linux's SocketCAN: a raw CAN socket (`socket(PF_CAN, SOCK_RAW, CAN_RAW)`) with
//! CAN-FD frames enabled, bound to one interface, every datagram one `struct canfd_frame` (linux/can.h).
//!
//! Raw `libc` rather than the `socketcan` crate: the link needs five calls and one 72-byte record, and with
//! the record's (de)serialization in [`to_record`]/[`from_record`] and the reads and writes here, the same
//! code runs on any socket that carries those records one a datagram — the tests run it over a Unix
//! `SOCK_SEQPACKET` pair, where only `socket()` and `bind()` differ from a bus. Only [`CanBus::open`] needs
//! a kernel with CAN support.

use anyhow::{bail, Result};
use std::ffi::CString;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::time::{Duration, Instant};
use tandem_core::wire::link::can::{CanFrame, DATA};

/// Bytes of a `struct canfd_frame` (`CANFD_MTU`).
pub const RECORD: usize = 72;
/// `can_id`'s flags (linux/can.h): an extended (29-bit) identifier, a remote request, an error frame.
const EFF_FLAG: u32 = 0x8000_0000;
const RTR_FLAG: u32 = 0x4000_0000;
const ERR_FLAG: u32 = 0x2000_0000;
const EFF_MASK: u32 = 0x1FFF_FFFF;
/// `flags`: the data phase at the fast bit rate.
const BRS: u8 = 0x01;
/// How long a write waits for room in the interface's transmit queue.
const QUEUE_PATIENCE: Duration = Duration::from_secs(1);

/// `frame` as the `struct canfd_frame` the kernel reads (linux/can.h): `can_id` (`u32`, host byte order)
/// at offset 0 with `CAN_EFF_FLAG` for the 29-bit identifier, `len` at 4, `flags` at 5 (`CANFD_BRS`),
/// `__res0` and `__res1` at 6 and 7 (zero), `data[64]` at 8.
pub fn to_record(frame: &CanFrame) -> [u8; RECORD] {
    let mut record = [0; RECORD];
    record[..4].copy_from_slice(&(frame.id & EFF_MASK | EFF_FLAG).to_ne_bytes());
    record[4] = frame.len;
    record[5] = BRS;
    record[8..].copy_from_slice(&frame.data);
    record
}

/// The frame a record holds, if it is one this link sends: a CAN-FD data frame (exactly [`RECORD`] bytes)
/// under an extended identifier, at most 64 data bytes (those past `len` read as zero). Anything else a
/// bus carries — classic frames (16-byte records), standard identifiers, remote and error frames — is not.
pub fn from_record(record: &[u8]) -> Option<CanFrame> {
    let record: &[u8; RECORD] = record.try_into().ok()?;
    let id = u32::from_ne_bytes([record[0], record[1], record[2], record[3]]);
    let len = usize::from(record[4]);
    if id & (EFF_FLAG | RTR_FLAG | ERR_FLAG) != EFF_FLAG || len > DATA {
        return None;
    }
    let mut data = [0; DATA];
    data[..len].copy_from_slice(&record[8..8 + len]);
    Some(CanFrame {
        id: id & EFF_MASK,
        len: record[4],
        data,
    })
}

/// A socket of `canfd_frame` records: a SocketCAN interface, or (in tests) one end of a socket pair.
#[derive(Debug)]
pub struct CanBus {
    fd: OwnedFd,
    name: String,
}

impl CanBus {
    /// The CAN-FD interface `interface` (`can0`): a raw CAN socket taking CAN-FD frames, bound to it. The
    /// errors say which step failed and what to do about it.
    pub fn open(interface: &str) -> Result<CanBus> {
        // SAFETY: a plain system call; the descriptor it returns is owned below.
        let fd = unsafe { libc::socket(libc::PF_CAN, libc::SOCK_RAW | libc::SOCK_CLOEXEC, libc::CAN_RAW) };
        if fd < 0 {
            bail!(
                "no CAN support in this kernel (socket(PF_CAN, SOCK_RAW, CAN_RAW) failed: {}): load it with \
                 `modprobe can-raw` (and `modprobe vcan` for a virtual bus), or use a machine with a CAN \
                 interface",
                io::Error::last_os_error()
            );
        }
        // SAFETY: `fd` was just returned by socket() and nothing else owns it.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        let on: libc::c_int = 1;
        // SAFETY: `on` is a live c_int and its size is passed with it.
        let set = unsafe {
            libc::setsockopt(
                fd.as_raw_fd(),
                libc::SOL_CAN_RAW,
                libc::CAN_RAW_FD_FRAMES,
                (&on as *const libc::c_int).cast(),
                size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if set < 0 {
            bail!(
                "this kernel's raw CAN sockets take no CAN-FD frames (setsockopt CAN_RAW_FD_FRAMES failed: \
                 {}): CAN-FD needs Linux 3.6 or later",
                io::Error::last_os_error()
            );
        }
        let Ok(c_name) = CString::new(interface) else {
            bail!("`{interface}` is not an interface name");
        };
        // SAFETY: `c_name` is a NUL-terminated string that outlives the call.
        let index = unsafe { libc::if_nametoindex(c_name.as_ptr()) };
        if index == 0 {
            bail!(
                "no interface {interface} ({}): `ip link` lists this machine's; bring a CAN-FD one up with \
                 `ip link set {interface} up type can bitrate 1000000 dbitrate 5000000 fd on` (a virtual \
                 one: `ip link add dev {interface} type vcan mtu 72 && ip link set up {interface}`)",
                io::Error::last_os_error()
            );
        }
        // SAFETY: sockaddr_can is plain data; all zeros is a valid value of it.
        let mut addr: libc::sockaddr_can = unsafe { std::mem::zeroed() };
        addr.can_family = libc::AF_CAN as libc::sa_family_t;
        addr.can_ifindex = index as libc::c_int;
        // SAFETY: `addr` is a live sockaddr_can and its size is passed with it.
        let bound = unsafe {
            libc::bind(
                fd.as_raw_fd(),
                (&addr as *const libc::sockaddr_can).cast(),
                size_of::<libc::sockaddr_can>() as libc::socklen_t,
            )
        };
        if bound < 0 {
            bail!(
                "binding a raw CAN socket to {interface} failed ({}): is it a CAN interface?",
                io::Error::last_os_error()
            );
        }
        Ok(CanBus::from_socket(fd, interface))
    }

    /// The bus behind `fd`, a connected socket that carries one `canfd_frame` record a datagram (a bound
    /// raw CAN socket, or one end of a `SOCK_SEQPACKET` pair); `name` for messages.
    fn from_socket(fd: OwnedFd, name: &str) -> CanBus {
        CanBus {
            fd,
            name: name.to_string(),
        }
    }

    /// Two ends of a bus without the kernel's CAN: a Unix `SOCK_SEQPACKET` pair (datagrams with their
    /// boundaries; each end sees the other close), carrying the same records a raw CAN socket does, so
    /// that everything but [`CanBus::open`] runs where no CAN interface exists. `names` for messages.
    pub fn pair(names: [&str; 2]) -> Result<[CanBus; 2]> {
        let mut fds = [0; 2];
        // SAFETY: `fds` has room for the two descriptors.
        let r = unsafe {
            libc::socketpair(
                libc::AF_UNIX,
                libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC,
                0,
                fds.as_mut_ptr(),
            )
        };
        if r != 0 {
            bail!(
                "socketpair(AF_UNIX, SOCK_SEQPACKET) failed: {}",
                io::Error::last_os_error()
            );
        }
        // SAFETY: both were just returned by socketpair() and nothing else owns them.
        let fds = fds.map(|fd| unsafe { OwnedFd::from_raw_fd(fd) });
        let [a, b] = fds;
        Ok([CanBus::from_socket(a, names[0]), CanBus::from_socket(b, names[1])])
    }

    /// The interface's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Another handle on the same socket.
    pub fn try_clone(&self) -> io::Result<CanBus> {
        Ok(CanBus {
            fd: self.fd.try_clone()?,
            name: self.name.clone(),
        })
    }

    /// Sends `frame`, waiting up to a second while the interface's transmit queue is full.
    pub fn write(&self, frame: &CanFrame) -> Result<()> {
        let record = to_record(frame);
        let start = Instant::now();
        loop {
            // SAFETY: `record` is live for the call and its length is passed with it.
            let n = unsafe { libc::send(self.fd.as_raw_fd(), record.as_ptr().cast(), RECORD, 0) };
            if n == RECORD as isize {
                return Ok(());
            }
            let e = io::Error::last_os_error();
            match e.raw_os_error() {
                Some(libc::EINTR) => continue,
                Some(libc::ENOBUFS) if start.elapsed() < QUEUE_PATIENCE => {
                    std::thread::sleep(Duration::from_millis(1))
                }
                _ if n >= 0 => bail!("{}: sent {n} of a frame's {RECORD} bytes", self.name),
                _ => bail!(
                    "writing a frame to {} failed ({e}){}",
                    self.name,
                    write_hint(&e, &self.name)
                ),
            }
        }
    }

    /// The next frame of this link's kind ([`from_record`]; others are passed over), `None` if none came
    /// within `patience`.
    pub fn read(&self, patience: Duration) -> Result<Option<CanFrame>> {
        let deadline = Instant::now() + patience;
        // One byte more than a record: a longer datagram shows as one.
        let mut buf = [0u8; RECORD + 1];
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let mut poll = libc::pollfd {
                fd: self.fd.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            let ms = left.as_micros().div_ceil(1000).min(i32::MAX as u128) as libc::c_int;
            // SAFETY: one live pollfd.
            let ready = unsafe { libc::poll(&mut poll, 1, ms) };
            if ready == 0 {
                return Ok(None);
            }
            let n = if ready < 0 {
                -1
            } else {
                // SAFETY: `buf` is live for the call and its length is passed with it.
                unsafe { libc::recv(self.fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len(), 0) }
            };
            if n == 0 {
                bail!("{} closed", self.name);
            }
            if n < 0 {
                let e = io::Error::last_os_error();
                if !matches!(e.raw_os_error(), Some(libc::EINTR | libc::EAGAIN)) {
                    bail!("reading from {} failed ({e})", self.name);
                }
            } else if let Some(frame) = from_record(&buf[..n as usize]) {
                return Ok(Some(frame));
            }
        }
    }
}

/// What to do about a failed write.
fn write_hint(e: &io::Error, name: &str) -> String {
    match e.raw_os_error() {
        Some(libc::ENETDOWN) => {
            format!(": bring it up, `ip link set {name} up type can bitrate 1000000 dbitrate 5000000 fd on`")
        }
        Some(libc::EINVAL) => format!(": is {name} in CAN-FD mode (`ip link show {name}` says `mtu 72`)?"),
        Some(libc::ENOBUFS) => format!(
            ": its transmit queue stayed full for {} s — is anything on the bus acknowledging frames? (a \
             longer queue: `ip link set {name} txqueuelen 1000`)",
            QUEUE_PATIENCE.as_secs()
        ),
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u32, len: u8) -> CanFrame {
        let mut data = [0; DATA];
        for (i, b) in data[..usize::from(len)].iter_mut().enumerate() {
            *b = 0xA0 ^ i as u8;
        }
        CanFrame { id, len, data }
    }

    /// The record is linux/can.h's `struct canfd_frame` (libc's declaration of it) byte for byte, and reads
    /// back as the frame it was written from.
    #[test]
    fn records_are_the_kernels_canfd_frame() {
        assert_eq!(RECORD, libc::CANFD_MTU);
        assert_eq!(std::mem::offset_of!(libc::canfd_frame, can_id), 0);
        assert_eq!(std::mem::offset_of!(libc::canfd_frame, len), 4);
        assert_eq!(std::mem::offset_of!(libc::canfd_frame, flags), 5);
        assert_eq!(std::mem::offset_of!(libc::canfd_frame, data), 8);
        assert_eq!(
            (EFF_FLAG, EFF_MASK, BRS),
            (libc::CAN_EFF_FLAG, libc::CAN_EFF_MASK, libc::CANFD_BRS as u8)
        );
        assert_eq!((RTR_FLAG, ERR_FLAG), (libc::CAN_RTR_FLAG, libc::CAN_ERR_FLAG));

        let f = frame(0x0512_4B03, 48);
        let record = to_record(&f);
        // SAFETY: canfd_frame is plain data; all zeros is a valid value of it.
        let mut kernel: libc::canfd_frame = unsafe { std::mem::zeroed() };
        kernel.can_id = 0x0512_4B03 | libc::CAN_EFF_FLAG;
        kernel.len = 48;
        kernel.flags = libc::CANFD_BRS as u8;
        kernel.data = f.data;
        // SAFETY: a canfd_frame is RECORD bytes of plain data, without padding.
        let bytes: [u8; RECORD] = unsafe { std::mem::transmute(kernel) };
        assert_eq!(record, bytes);
        if cfg!(target_endian = "little") {
            assert_eq!(record[..8], [0x03, 0x4B, 0x12, 0x85, 48, 0x01, 0, 0]);
        }
        assert_eq!(from_record(&record), Some(f));
        for len in tandem_core::wire::link::can::LENGTHS {
            let f = frame(0x1FFF_FFFF, len as u8);
            assert_eq!(from_record(&to_record(&f)), Some(f));
        }
    }

    /// What is not this link's CAN-FD data frame under an extended identifier reads as nothing: bytes past
    /// `len` are not taken, and no record makes it panic.
    #[test]
    fn records_of_other_frames_are_passed_over() {
        let good = to_record(&frame(0x0300_0A00, 64));
        let with = |at: usize, byte: u8| {
            let mut r = good;
            r[at] = byte;
            r
        };
        let id_byte = if cfg!(target_endian = "little") { 3 } else { 0 };
        assert_eq!(from_record(&good[..16]), None, "a classic frame's record");
        assert_eq!(from_record(&[good.as_slice(), &[0]].concat()), None);
        assert_eq!(from_record(&with(id_byte, 0x05)), None, "a standard identifier");
        assert_eq!(from_record(&with(id_byte, 0xC3)), None, "a remote frame");
        assert_eq!(from_record(&with(id_byte, 0xA3)), None, "an error frame");
        assert_eq!(from_record(&with(4, 65)), None, "65 data bytes");
        let short = from_record(&with(4, 8)).unwrap();
        assert_eq!((short.len, &short.data[8..]), (8, &[0u8; 56][..]));
        for len in 0..=255u8 {
            let _ = from_record(&with(4, len));
        }
    }

    /// The reads and writes over a socket of records: what one end writes the other reads, records of
    /// other frames between them are passed over, an empty bus times out, a closed one is an error.
    #[test]
    fn frames_cross_a_socket_of_records() {
        let [host, board] = CanBus::pair(["host", "board"]).unwrap();
        let f = frame(0x0300_0A01, 12);
        host.write(&f).unwrap();
        let classic = [0u8; 16];
        // SAFETY: `classic` is live for the call.
        let n = unsafe { libc::send(host.fd.as_raw_fd(), classic.as_ptr().cast(), classic.len(), 0) };
        assert_eq!(n, 16);
        host.write(&f).unwrap();
        assert_eq!(board.read(Duration::from_secs(1)).unwrap(), Some(f));
        assert_eq!(board.read(Duration::from_secs(1)).unwrap(), Some(f));
        let start = Instant::now();
        assert_eq!(board.read(Duration::from_millis(50)).unwrap(), None);
        assert!(start.elapsed() >= Duration::from_millis(50));
        drop(host);
        let closed = board.read(Duration::from_secs(1)).unwrap_err().to_string();
        assert!(closed.contains("board closed"), "{closed}");
    }

    /// Opening an interface that is not there fails with the reason, not a panic: here, a kernel without
    /// CAN; on a kernel with it, the missing interface.
    #[test]
    fn opening_a_missing_bus_says_why() {
        let e = CanBus::open("tandemnone0").unwrap_err().to_string();
        let no_can = e
            .starts_with("no CAN support in this kernel (socket(PF_CAN, SOCK_RAW, CAN_RAW) failed: ")
            && e.contains("modprobe can-raw");
        let no_interface = e.starts_with("no interface tandemnone0 (");
        assert!(no_can || no_interface, "{e}");
        eprintln!("{e}");
        let e = CanBus::open("can\0").unwrap_err().to_string();
        assert!(
            e.contains("not an interface name") || e.starts_with("no CAN support"),
            "{e}"
        );
    }
}
