//! Reading recorded NatNet traffic: pcap and pcapng files (by `pcap-file`) down to the UDP
//! payloads, with their capture timestamps.
//!
//! Link layers: Ethernet (with 802.1Q/QinQ tags), BSD loopback (NULL, LOOP), raw IPv4, Linux
//! cooked (SLL, SLL2). IPv4 only (NatNet is IPv4); fragmented datagrams (a big frame over a
//! 1500-byte MTU) are reassembled. Anything else is counted in [`CaptureStats`], not dropped
//! silently.
//!
//! pcapng timestamps: `pcap-file` 2.0 returns an Enhanced Packet Block's raw timestamp as if it
//! were nanoseconds; the real unit is the interface's `if_tsresol` (default microseconds), so
//! the raw count is rescaled here.

use pcap_file::pcap::PcapReader;
use pcap_file::pcapng::blocks::interface_description::InterfaceDescriptionOption;
use pcap_file::pcapng::{Block, PcapNgReader};
use pcap_file::DataLink;
use std::collections::HashMap;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};

/// One UDP datagram found in a capture.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CapturedDatagram {
    /// Capture timestamp, ns since the Unix epoch (as recorded).
    pub ts_ns: u64,
    /// Source address.
    pub src: SocketAddrV4,
    /// Destination address.
    pub dst: SocketAddrV4,
    /// The UDP payload.
    pub payload: Vec<u8>,
}

/// What a capture held besides IPv4/UDP datagrams.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CaptureStats {
    /// Packets (records) read.
    pub packets: u64,
    /// Not IPv4 (ARP, IPv6, ...).
    pub not_ipv4: u64,
    /// IPv4 but not UDP.
    pub not_udp: u64,
    /// Cut short or with inconsistent headers (snap length, corruption).
    pub broken: u64,
    /// Fragments that never completed a datagram.
    pub incomplete_fragments: u64,
    /// Link-layer types this reader does not know.
    pub unknown_link: u64,
}

/// Reading a capture failed.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The file could not be read.
    #[error("cannot read the capture {path}: {cause}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// Neither pcap nor pcapng.
    #[error("{path} is neither pcap nor pcapng (first bytes {magic:02x?})")]
    Format {
        /// The file.
        path: PathBuf,
        /// Its first bytes.
        magic: Vec<u8>,
    },
    /// The pcap/pcapng structure is broken.
    #[error("{path}: broken {format} structure after {packets} packets: {cause}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// pcap or pcapng.
        format: &'static str,
        /// Packets read before the error.
        packets: u64,
        /// pcap-file's reason.
        cause: String,
    },
}

/// The UDP datagrams of a capture, in file order.
#[derive(Debug, Clone, Default)]
pub struct Capture {
    /// The datagrams.
    pub datagrams: Vec<CapturedDatagram>,
    /// What else was there.
    pub stats: CaptureStats,
}

impl Capture {
    /// Reads a pcap or pcapng file (told apart by its magic number).
    pub fn read(path: impl AsRef<Path>) -> Result<Self, CaptureError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|cause| CaptureError::Read {
            path: path.to_path_buf(),
            cause,
        })?;
        Self::parse(path, &bytes)
    }

    /// Parses capture bytes (`path` only names the source in errors).
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<Self, CaptureError> {
        let magic = bytes.get(..4).unwrap_or(bytes);
        match magic {
            [0x0a, 0x0d, 0x0d, 0x0a] => parse_pcapng(path, bytes),
            [0xd4, 0xc3, 0xb2, 0xa1]
            | [0xa1, 0xb2, 0xc3, 0xd4]
            | [0x4d, 0x3c, 0xb2, 0xa1]
            | [0xa1, 0xb2, 0x3c, 0x4d] => parse_pcap(path, bytes),
            _ => Err(CaptureError::Format {
                path: path.to_path_buf(),
                magic: magic.to_vec(),
            }),
        }
    }

    /// The datagrams from or to `port`.
    pub fn on_port(&self, port: u16) -> impl Iterator<Item = &CapturedDatagram> {
        self.datagrams
            .iter()
            .filter(move |d| d.src.port() == port || d.dst.port() == port)
    }
}

fn parse_pcap(path: &Path, bytes: &[u8]) -> Result<Capture, CaptureError> {
    let err = |packets: u64, cause: String| CaptureError::Parse {
        path: path.to_path_buf(),
        format: "pcap",
        packets,
        cause,
    };
    let mut reader = PcapReader::new(bytes).map_err(|e| err(0, e.to_string()))?;
    let link = u32::from(reader.header().datalink);
    let mut out = Extractor::default();
    while let Some(p) = reader.next_packet() {
        let p = p.map_err(|e| err(out.capture.stats.packets, e.to_string()))?;
        out.packet(link, p.timestamp.as_nanos() as u64, &p.data);
    }
    Ok(out.finish())
}

fn parse_pcapng(path: &Path, bytes: &[u8]) -> Result<Capture, CaptureError> {
    let err = |packets: u64, cause: String| CaptureError::Parse {
        path: path.to_path_buf(),
        format: "pcapng",
        packets,
        cause,
    };
    let mut reader = PcapNgReader::new(bytes).map_err(|e| err(0, e.to_string()))?;
    // per interface of the current section: link type and timestamp resolution
    let mut interfaces: Vec<(u32, u8)> = Vec::new();
    let mut out = Extractor::default();
    let mut last_ts = 0u64;
    while let Some(b) = reader.next_block() {
        let b = b.map_err(|e| err(out.capture.stats.packets, e.to_string()))?;
        match b {
            Block::SectionHeader(_) => interfaces.clear(),
            Block::InterfaceDescription(idb) => {
                let tsresol = idb
                    .options
                    .iter()
                    .find_map(|o| match o {
                        InterfaceDescriptionOption::IfTsResol(r) => Some(*r),
                        _ => None,
                    })
                    .unwrap_or(6);
                interfaces.push((u32::from(idb.linktype), tsresol));
            }
            Block::EnhancedPacket(epb) => {
                let Some(&(link, tsresol)) = interfaces.get(epb.interface_id as usize) else {
                    out.capture.stats.packets += 1;
                    out.capture.stats.broken += 1;
                    continue;
                };
                // pcap-file stored the raw count as nanoseconds: rescale by if_tsresol
                let raw = epb.timestamp.as_nanos();
                last_ts = ticks_to_ns(raw, tsresol);
                out.packet(link, last_ts, &epb.data);
            }
            Block::SimplePacket(spb) => {
                // no timestamp, no interface id: interface 0, the previous packet's time
                match interfaces.first() {
                    Some(&(link, _)) => out.packet(link, last_ts, &spb.data),
                    None => {
                        out.capture.stats.packets += 1;
                        out.capture.stats.broken += 1;
                    }
                }
            }
            _ => {}
        }
    }
    Ok(out.finish())
}

/// A pcapng timestamp of resolution `tsresol` (bit 7 clear: 10^-n s, set: 2^-n s) in ns.
pub fn ticks_to_ns(raw: u128, tsresol: u8) -> u64 {
    let n = (tsresol & 0x7f) as u32;
    let ns = if tsresol & 0x80 == 0 {
        if n <= 9 {
            raw.saturating_mul(10u128.pow(9 - n))
        } else {
            raw / 10u128.pow((n - 9).min(38))
        }
    } else if n < 127 {
        raw.saturating_mul(1_000_000_000) >> n
    } else {
        0
    };
    ns.min(u64::MAX as u128) as u64
}

type FragKey = (Ipv4Addr, Ipv4Addr, u16);

#[derive(Debug, Default)]
struct Fragments {
    pieces: Vec<(usize, Vec<u8>)>,
    total: Option<usize>,
    header: Vec<u8>,
}

#[derive(Debug, Default)]
struct Extractor {
    capture: Capture,
    fragments: HashMap<FragKey, Fragments>,
}

/// Most fragmented datagrams pending reassembly at once.
const MAX_PENDING_FRAGMENTS: usize = 64;

impl Extractor {
    fn finish(mut self) -> Capture {
        self.capture.stats.incomplete_fragments += self
            .fragments
            .values()
            .map(|f| f.pieces.len() as u64)
            .sum::<u64>();
        self.capture
    }

    fn packet(&mut self, link: u32, ts_ns: u64, data: &[u8]) {
        self.capture.stats.packets += 1;
        match link_payload(link, data) {
            Link::Ipv4(ip) => self.ipv4(ts_ns, ip),
            Link::Other => self.capture.stats.not_ipv4 += 1,
            Link::Broken => self.capture.stats.broken += 1,
            Link::Unknown => self.capture.stats.unknown_link += 1,
        }
    }

    fn ipv4(&mut self, ts_ns: u64, ip: &[u8]) {
        let stats = &mut self.capture.stats;
        if ip.len() < 20 || ip[0] >> 4 != 4 {
            stats.broken += 1;
            return;
        }
        let ihl = (ip[0] & 0x0f) as usize * 4;
        let total = u16::from_be_bytes([ip[2], ip[3]]) as usize;
        if ihl < 20 || total < ihl || total > ip.len() {
            stats.broken += 1;
            return;
        }
        let ip = &ip[..total];
        if ip[9] != 17 {
            stats.not_udp += 1;
            return;
        }
        let src = Ipv4Addr::new(ip[12], ip[13], ip[14], ip[15]);
        let dst = Ipv4Addr::new(ip[16], ip[17], ip[18], ip[19]);
        let flags_frag = u16::from_be_bytes([ip[6], ip[7]]);
        let more = flags_frag & 0x2000 != 0;
        let offset = (flags_frag & 0x1fff) as usize * 8;
        if !more && offset == 0 {
            self.udp(ts_ns, src, dst, &ip[ihl..]);
            return;
        }
        // a fragment: collect until the datagram is whole
        let key = (src, dst, u16::from_be_bytes([ip[4], ip[5]]));
        if !self.fragments.contains_key(&key) && self.fragments.len() >= MAX_PENDING_FRAGMENTS {
            if let Some(k) = self.fragments.keys().next().copied() {
                if let Some(f) = self.fragments.remove(&k) {
                    self.capture.stats.incomplete_fragments += f.pieces.len() as u64;
                }
            }
        }
        let entry = self.fragments.entry(key).or_default();
        entry.pieces.push((offset, ip[ihl..].to_vec()));
        if !more {
            entry.total = Some(offset + (total - ihl));
        }
        if offset == 0 {
            entry.header = ip[..ihl].to_vec();
        }
        let Some(len) = entry.total else { return };
        entry.pieces.sort_by_key(|p| p.0);
        let mut covered = 0;
        for (o, d) in &entry.pieces {
            if *o > covered {
                return; // a hole
            }
            covered = covered.max(o + d.len());
        }
        if covered < len {
            return;
        }
        let mut whole = vec![0u8; len];
        for (o, d) in &entry.pieces {
            let end = (o + d.len()).min(len);
            if *o < end {
                whole[*o..end].copy_from_slice(&d[..end - o]);
            }
        }
        self.fragments.remove(&key);
        self.udp(ts_ns, src, dst, &whole);
    }

    fn udp(&mut self, ts_ns: u64, src: Ipv4Addr, dst: Ipv4Addr, u: &[u8]) {
        if u.len() < 8 {
            self.capture.stats.broken += 1;
            return;
        }
        let sport = u16::from_be_bytes([u[0], u[1]]);
        let dport = u16::from_be_bytes([u[2], u[3]]);
        let len = u16::from_be_bytes([u[4], u[5]]) as usize;
        if len < 8 || len > u.len() {
            self.capture.stats.broken += 1;
            return;
        }
        self.capture.datagrams.push(CapturedDatagram {
            ts_ns,
            src: SocketAddrV4::new(src, sport),
            dst: SocketAddrV4::new(dst, dport),
            payload: u[8..len].to_vec(),
        });
    }
}

enum Link<'a> {
    Ipv4(&'a [u8]),
    Other,
    Broken,
    Unknown,
}

fn link_payload(link: u32, d: &[u8]) -> Link<'_> {
    const ETHERTYPE_IPV4: u16 = 0x0800;
    let be16 = |d: &[u8], at: usize| d.get(at..at + 2).map(|b| u16::from_be_bytes([b[0], b[1]]));
    match DataLink::from(link) {
        DataLink::ETHERNET => {
            let mut at = 12;
            loop {
                match be16(d, at) {
                    Some(0x8100) | Some(0x88a8) | Some(0x9100) => at += 4,
                    Some(ETHERTYPE_IPV4) => {
                        return d.get(at + 2..).map_or(Link::Broken, Link::Ipv4)
                    }
                    Some(_) => return Link::Other,
                    None => return Link::Broken,
                }
            }
        }
        DataLink::NULL | DataLink::LOOP => match d.get(..4) {
            // AF_INET is 2 in either byte order
            Some([2, 0, 0, 0]) | Some([0, 0, 0, 2]) => Link::Ipv4(&d[4..]),
            Some(_) => Link::Other,
            None => Link::Broken,
        },
        DataLink::RAW | DataLink::IPV4 => match d.first() {
            Some(b) if b >> 4 == 4 => Link::Ipv4(d),
            Some(_) => Link::Other,
            None => Link::Broken,
        },
        DataLink::LINUX_SLL => match be16(d, 14) {
            Some(ETHERTYPE_IPV4) => d.get(16..).map_or(Link::Broken, Link::Ipv4),
            Some(_) => Link::Other,
            None => Link::Broken,
        },
        DataLink::LINUX_SLL2 => match be16(d, 0) {
            Some(ETHERTYPE_IPV4) => d.get(20..).map_or(Link::Broken, Link::Ipv4),
            Some(_) => Link::Other,
            None => Link::Broken,
        },
        _ => Link::Unknown,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tsresol_scales() {
        assert_eq!(ticks_to_ns(5, 6), 5_000);
        assert_eq!(ticks_to_ns(5, 9), 5);
        assert_eq!(ticks_to_ns(5000, 12), 5);
        assert_eq!(ticks_to_ns(1 << 10, 0x80 | 10), 1_000_000_000);
    }

    fn ipv4_udp(id: u16, frag: u16, payload: &[u8], udp_header: bool) -> Vec<u8> {
        let mut body = Vec::new();
        if udp_header {
            body.extend_from_slice(&1511u16.to_be_bytes());
            body.extend_from_slice(&50000u16.to_be_bytes());
            body.extend_from_slice(&((8 + payload.len()) as u16).to_be_bytes());
            body.extend_from_slice(&[0, 0]);
        }
        body.extend_from_slice(payload);
        let mut ip = vec![0x45, 0];
        ip.extend_from_slice(&((20 + body.len()) as u16).to_be_bytes());
        ip.extend_from_slice(&id.to_be_bytes());
        ip.extend_from_slice(&frag.to_be_bytes());
        ip.extend_from_slice(&[64, 17, 0, 0, 10, 0, 0, 1, 10, 0, 0, 2]);
        ip.extend_from_slice(&body);
        ip
    }

    #[test]
    fn reassembles_fragments_in_any_order() {
        let payload: Vec<u8> = (0..40u8).collect();
        // UDP header (8) + 40 payload = 48 bytes: fragments of 24 + 24
        let whole = ipv4_udp(7, 0, &payload, true);
        let udp = &whole[20..];
        let mut a = whole[..20].to_vec();
        a.extend_from_slice(&udp[..24]);
        a[2..4].copy_from_slice(&44u16.to_be_bytes());
        a[6..8].copy_from_slice(&0x2000u16.to_be_bytes());
        let mut b = whole[..20].to_vec();
        b.extend_from_slice(&udp[24..]);
        b[2..4].copy_from_slice(&44u16.to_be_bytes());
        b[6..8].copy_from_slice(&3u16.to_be_bytes()); // offset 24 = 3 * 8
        let mut x = Extractor::default();
        x.packet(101, 1, &b);
        assert!(x.capture.datagrams.is_empty());
        x.packet(101, 2, &a);
        let c = x.finish();
        assert_eq!(c.datagrams.len(), 1);
        assert_eq!(c.datagrams[0].payload, payload);
        assert_eq!(c.datagrams[0].src.port(), 1511);
        assert_eq!(c.stats.incomplete_fragments, 0);
    }

    #[test]
    fn broken_packets_are_counted() {
        let mut x = Extractor::default();
        x.packet(101, 0, &[0x45, 0, 0]);
        let mut bad = ipv4_udp(1, 0, &[1, 2, 3], true);
        bad[24..26].copy_from_slice(&200u16.to_be_bytes()); // UDP length beyond the packet
        x.packet(101, 0, &bad);
        x.packet(1, 0, &[0u8; 10]); // Ethernet cut short
        x.packet(9999, 0, &[0u8; 40]);
        let c = x.finish();
        assert!(c.datagrams.is_empty());
        assert_eq!(c.stats.broken, 3);
        assert_eq!(c.stats.unknown_link, 1);
        assert_eq!(c.stats.packets, 4);
    }

    #[test]
    fn neither_pcap_nor_pcapng_is_an_error() {
        let e = Capture::parse(Path::new("x.bin"), b"hello world").expect_err("not a capture");
        assert!(e.to_string().contains("neither pcap nor pcapng"), "{e}");
    }
}
