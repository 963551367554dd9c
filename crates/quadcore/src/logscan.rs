//! Message walks of the self-describing binary flight logs, the serial part of reading them (the decoding of
//! each message type is vectorised on the Python side).
//!
//! - ArduPilot DataFlash: `0xA3 0x95 <type>` then a payload whose length the log's FMT messages (type 128:
//!   type at byte 3, length at byte 4) declare. Bytes that do not start a known message are skipped to the next
//!   header of a known type whose end is followed by another header (or the end of the file).
//! - PX4 ULog: after the 16-byte file header, messages `<u16 size><u8 type><payload>`.

/// Where the messages of a DataFlash log are, and what could not be read.
#[derive(Debug, Clone, Default)]
pub struct DataFlashWalk {
    /// Byte offset of every message, in file order.
    pub offsets: Vec<u64>,
    /// Message type of every message.
    pub types: Vec<u8>,
    /// Bytes skipped because they did not start a known message.
    pub skipped: usize,
    /// Number of places where bytes were skipped.
    pub skip_places: usize,
    /// Offset of the first skipped byte.
    pub first_skip: Option<usize>,
    /// `(offset, type, length)` of a last message running past the end of the file.
    pub cut_short: Option<(usize, u8, usize)>,
}

const HEAD0: u8 = 0xA3;
const HEAD1: u8 = 0x95;
const FMT_TYPE: u8 = 128;
const FMT_LEN: usize = 89;

/// Walk a DataFlash log once.
pub fn dataflash_walk(d: &[u8]) -> DataFlashWalk {
    let n = d.len();
    let mut lengths = [0usize; 256];
    lengths[FMT_TYPE as usize] = FMT_LEN;
    let mut w = DataFlashWalk::default();
    let mut off = 0usize;
    while off + 3 <= n {
        if d[off] == HEAD0 && d[off + 1] == HEAD1 {
            let typ = d[off + 2];
            let len = lengths[typ as usize];
            if len > 0 {
                if off + len > n {
                    w.cut_short = Some((off, typ, len));
                    break;
                }
                if typ == FMT_TYPE {
                    let (t_new, l_new) = (d[off + 3], usize::from(d[off + 4]));
                    if l_new >= 3 && t_new != FMT_TYPE {
                        lengths[t_new as usize] = l_new;
                    }
                }
                w.offsets.push(off as u64);
                w.types.push(typ);
                off += len;
                continue;
            }
        }
        off = resync(d, off, &lengths, &mut w);
    }
    if w.cut_short.is_none() && off < n && n - off < 3 {
        w.cut_short = Some((off, 0, 3));
    }
    w
}

fn resync(d: &[u8], off: usize, lengths: &[usize; 256], w: &mut DataFlashWalk) -> usize {
    let n = d.len();
    let mut pos = off + 1;
    let found = loop {
        if pos + 3 > n {
            break n;
        }
        if d[pos] == HEAD0 && d[pos + 1] == HEAD1 {
            let len = lengths[d[pos + 2] as usize];
            if len > 0
                && (pos + len == n
                    || (pos + len + 2 <= n && d[pos + len] == HEAD0 && d[pos + len + 1] == HEAD1))
            {
                break pos;
            }
        }
        pos += 1;
    };
    w.skipped += found - off;
    w.skip_places += 1;
    if w.first_skip.is_none() {
        w.first_skip = Some(off);
    }
    found
}

/// How a ULog message walk ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UlogEnd {
    /// At the end of the file, after a complete message.
    Complete,
    /// A message runs past the end of the file.
    CutShort,
    /// A header that no ULog writer produces (corruption).
    Corrupt,
}

/// Follow ULog message headers from the end of the 16-byte file header: the offset reached and how it ended.
pub fn ulog_walk(d: &[u8]) -> (usize, UlogEnd) {
    let n = d.len();
    let mut off = 16usize;
    while off + 3 <= n {
        let size = usize::from(d[off]) | (usize::from(d[off + 1]) << 8);
        let typ = d[off + 2];
        if !b"FIMPQABDLCSOR".contains(&typ) || (size == 0 && typ != b'S') {
            return (off, UlogEnd::Corrupt);
        }
        if off + 3 + size > n {
            return (off, UlogEnd::CutShort);
        }
        off += 3 + size;
    }
    if off >= n {
        (off.min(n), UlogEnd::Complete)
    } else {
        (off, UlogEnd::CutShort)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fmt(typ: u8, len: u8) -> Vec<u8> {
        let mut m = vec![HEAD0, HEAD1, FMT_TYPE, typ, len];
        m.resize(FMT_LEN, 0);
        m
    }

    #[test]
    fn walks_skips_and_cuts() {
        let mut d = fmt(5, 7);
        for k in 0..3u8 {
            d.extend_from_slice(&[HEAD0, HEAD1, 5, k, k, k, k]);
        }
        let clean = dataflash_walk(&d);
        assert_eq!(clean.types, vec![128, 5, 5, 5]);
        assert_eq!(clean.skipped, 0);
        assert!(clean.cut_short.is_none());
        let mut bad = d.clone();
        bad.splice(FMT_LEN + 7..FMT_LEN + 7, [0u8; 10]);
        let w = dataflash_walk(&bad);
        assert_eq!((w.skipped, w.skip_places, w.types.len()), (10, 1, 4));
        let w = dataflash_walk(&d[..d.len() - 2]);
        assert_eq!(w.cut_short, Some((FMT_LEN + 14, 5, 7)));
        assert_eq!(w.types.len(), 3);
    }

    #[test]
    fn ulog_ends() {
        let mut d = vec![0u8; 16];
        d.extend_from_slice(&[2, 0, b'I', 1, 2]);
        assert_eq!(ulog_walk(&d), (21, UlogEnd::Complete));
        assert_eq!(ulog_walk(&d[..20]), (16, UlogEnd::CutShort));
        d.extend_from_slice(&[0, 0, 0]);
        assert_eq!(ulog_walk(&d), (21, UlogEnd::Corrupt));
    }
}
