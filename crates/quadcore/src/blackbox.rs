//! Betaflight / INAV / Cleanflight blackbox log decoder (data versions 1 and 2).
//!
//! A port of the reference decoder (`blackbox_decode`, betaflight/blackbox-tools `src/parser.c` and
//! `src/decoders.c`): the same encodings, predictors, history rules (an I-frame becomes both the previous and the
//! previous-previous frame), frame validation (a frame counts only if the next byte starts a frame; time and
//! iteration may not run backwards or jump too far) and 32-bit time rollover. Main frames are returned as
//! `i64` rows in the firmware's raw units; the caller applies the units from the headers. A corrupt frame makes
//! the decoder search for the next frame from the byte after its marker, and main frames are skipped until the
//! next valid I-frame, as the reference does.

use crate::error::{QuadError, Result};

/// The first header line of every log in a file.
pub const LOG_MARKER: &[u8] = b"H Product:Blackbox flight data recorder by Nicholas Sherlock";
const MAX_FRAME_LEN: usize = 256;
const MAX_TIME_JUMP: i64 = 10_000_000;
const MAX_ITERATION_JUMP: i64 = 5_000;
const MAX_FIELDS: usize = 128;

/// Byte offsets where the logs of a blackbox file start.
pub fn log_starts(data: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut pos = 0;
    while pos + LOG_MARKER.len() <= data.len() {
        match find(&data[pos..], LOG_MARKER) {
            Some(i) => {
                out.push(pos + i);
                pos += i + LOG_MARKER.len();
            }
            None => break,
        }
    }
    out
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// One decoded log: main-frame rows (`time` in us first, then the `Field I name` fields).
#[derive(Debug, Clone, Default)]
pub struct BlackboxLog {
    /// Field names of a row: "time" then the main-frame fields as the header names them (with loopIteration).
    pub names: Vec<String>,
    /// Row-major values, `frames x names.len()`.
    pub values: Vec<i64>,
    /// Number of main frames decoded.
    pub frames: usize,
    /// An end-of-log event closed the log (a log without it was cut short).
    pub ended: bool,
    /// Frames found corrupt (their bytes did not end where a frame starts) or out of sequence.
    pub corrupt_frames: usize,
    /// Bytes of the log's data section read before the end (or the end-of-log event).
    pub bytes_read: usize,
    /// Size of the log's data section in the file.
    pub bytes_total: usize,
    /// Logging-resume events (the firmware paused logging and resumed).
    pub resumes: usize,
}

#[derive(Debug, Clone, Default)]
struct FrameDef {
    names: Vec<String>,
    signed: Vec<bool>,
    predictor: Vec<u32>,
    encoding: Vec<u32>,
}

impl FrameDef {
    fn len(&self) -> usize {
        self.names
            .len()
            .max(self.predictor.len())
            .max(self.encoding.len())
    }
}

#[derive(Debug, Clone)]
struct Header {
    i: FrameDef,
    p: FrameDef,
    s: FrameDef,
    g: FrameDef,
    h: FrameDef,
    i_interval: i64,
    p_num: i64,
    p_denom: i64,
    data_version: i64,
    minthrottle: i64,
    vbatref: i64,
    motor_low: i64,
}

fn ints(v: &str) -> Vec<i64> {
    v.split(',')
        .map(|x| x.trim().parse::<i64>().unwrap_or(0))
        .collect()
}

/// Parse the header lines from `start`; returns the header and the offset of the first data byte.
fn parse_header(data: &[u8], start: usize, end: usize) -> Result<(Header, usize)> {
    let mut h = Header {
        i: FrameDef::default(),
        p: FrameDef::default(),
        s: FrameDef::default(),
        g: FrameDef::default(),
        h: FrameDef::default(),
        i_interval: 32,
        p_num: 1,
        p_denom: 1,
        data_version: 2,
        minthrottle: 1150,
        vbatref: 4095,
        motor_low: 1150,
    };
    let mut pos = start;
    while pos < end && data[pos] == b'H' {
        let line_end = data[pos..end]
            .iter()
            .position(|&c| c == b'\n')
            .map_or(end, |i| pos + i);
        let line = String::from_utf8_lossy(&data[pos..line_end]);
        pos = (line_end + 1).min(end);
        let Some(body) = line.strip_prefix("H ") else {
            continue;
        };
        let Some((key, value)) = body.split_once(':') else {
            continue;
        };
        let value = value.trim_end_matches('\r');
        if let Some(rest) = key.strip_prefix("Field ") {
            let mut parts = rest.splitn(2, ' ');
            let kind = parts.next().unwrap_or("");
            let what = parts.next().unwrap_or("");
            let def = match kind {
                "I" => &mut h.i,
                "P" => &mut h.p,
                "S" => &mut h.s,
                "G" => &mut h.g,
                "H" => &mut h.h,
                _ => continue,
            };
            match what {
                "name" => def.names = value.split(',').map(|s| s.to_string()).collect(),
                "signed" => def.signed = ints(value).into_iter().map(|x| x != 0).collect(),
                "predictor" => def.predictor = ints(value).into_iter().map(|x| x as u32).collect(),
                "encoding" => def.encoding = ints(value).into_iter().map(|x| x as u32).collect(),
                _ => {}
            }
        } else {
            match key {
                "I interval" => h.i_interval = value.trim().parse::<i64>().unwrap_or(32).max(1),
                "P interval" => {
                    if let Some((n, d)) = value.split_once('/') {
                        h.p_num = n.trim().parse().unwrap_or(1);
                        h.p_denom = d.trim().parse::<i64>().unwrap_or(1).max(1);
                    }
                }
                "Data version" => h.data_version = value.trim().parse().unwrap_or(2),
                "minthrottle" => h.minthrottle = value.trim().parse().unwrap_or(1150),
                "vbatref" => h.vbatref = value.trim().parse().unwrap_or(4095),
                "motorOutput" => h.motor_low = ints(value).first().copied().unwrap_or(1150),
                _ => {}
            }
        }
    }
    // P frames share the I frame's names and signedness
    h.p.names = h.i.names.clone();
    h.p.signed = h.i.signed.clone();
    // GPS home coordinates come in (lat, lon) pairs with one predictor id; the second of a pair is id 256
    for k in 1..h.g.predictor.len() {
        if h.g.predictor[k - 1] == 7 && h.g.predictor[k] == 7 {
            h.g.predictor[k] = 256;
        }
    }
    let n = h.i.names.len();
    if n == 0 {
        return Err(QuadError::InvalidInput(
            "blackbox log: no 'Field I name' header (the field definitions are missing)".into(),
        ));
    }
    if n > MAX_FIELDS {
        return Err(QuadError::InvalidInput(format!(
            "blackbox log: {n} main-frame fields, more than the format allows ({MAX_FIELDS})"
        )));
    }
    for (name, def) in [("I", &h.i), ("P", &h.p)] {
        if def.predictor.len() < n || def.encoding.len() < n {
            return Err(QuadError::InvalidInput(format!(
                "blackbox log: the {name}-frame predictor/encoding headers list fewer than the {n} fields"
            )));
        }
    }
    if !(1..=2).contains(&h.data_version) {
        return Err(QuadError::InvalidInput(format!(
            "blackbox log: data version {} is not supported (1 and 2 are)",
            h.data_version
        )));
    }
    Ok((h, pos))
}

struct Stream<'a> {
    d: &'a [u8],
    pos: usize,
    end: usize,
    bit: u8,
    eof: bool,
}

impl Stream<'_> {
    fn byte(&mut self) -> i64 {
        if self.pos < self.end {
            let b = self.d[self.pos];
            self.pos += 1;
            i64::from(b)
        } else {
            self.eof = true;
            -1
        }
    }

    fn u8(&mut self) -> u8 {
        self.byte().max(0) as u8
    }

    fn align(&mut self) {
        if self.bit != 7 {
            self.bit = 7;
            self.pos += 1;
        }
    }

    fn uvb(&mut self) -> u32 {
        let mut result: u32 = 0;
        let mut shift = 0;
        for _ in 0..5 {
            let c = self.byte();
            if c < 0 {
                return 0;
            }
            result |= ((c as u32) & 0x7f).wrapping_shl(shift);
            if c < 128 {
                return result;
            }
            shift += 7;
        }
        0 // longer than 5 bytes: corrupt
    }

    fn svb(&mut self) -> i32 {
        zigzag(self.uvb())
    }

    fn bits(&mut self, n: u32) -> u32 {
        let bytes = n.div_ceil(8) as usize;
        if self.pos + bytes > self.end {
            self.pos = self.end;
            self.bit = 7;
            self.eof = true;
            return 0;
        }
        let mut result: u32 = 0;
        for k in (0..n).rev() {
            if self.pos >= self.end {
                self.eof = true;
                return 0;
            }
            result |= u32::from((self.d[self.pos] >> self.bit) & 1) << k;
            if self.bit == 0 {
                self.pos += 1;
                self.bit = 7;
            } else {
                self.bit -= 1;
            }
        }
        result
    }

    /// The length prefix of an Elias code: the number of zero bits before the first one (at most 32; None past
    /// the end or beyond 32).
    fn zero_run(&mut self) -> Option<u32> {
        let mut n = 0u32;
        while n <= 32 && self.bits(1) == 0 && !self.eof {
            n += 1;
        }
        (!self.eof && n <= 32).then_some(n)
    }

    /// The value `(1 << n | next n bits) - 1`; its all-ones form is followed by one escape bit (0: 0xFFFF_FFFE).
    fn elias_value(&mut self, n: u32) -> u32 {
        let rest = self.bits(n);
        let result = (1u64 << n) | u64::from(rest);
        if result == 0xFFFF_FFFF {
            return if self.bits(1) == 0 {
                0xFFFF_FFFE
            } else {
                0xFFFF_FFFF
            };
        }
        (result - 1) as u32
    }

    fn elias_delta_u32(&mut self) -> u32 {
        let Some(len_bits) = self.zero_run() else {
            return 0;
        };
        let low = self.bits(len_bits);
        let length = ((1u64 << len_bits) | u64::from(low)) - 1;
        if self.eof || length > 32 {
            return 0;
        }
        self.elias_value(length as u32)
    }

    fn elias_gamma_u32(&mut self) -> u32 {
        match self.zero_run() {
            Some(n) => self.elias_value(n),
            None => 0,
        }
    }

    fn tag2_3s32(&mut self, v: &mut [i64; 8]) {
        let mut lead = self.u8();
        match lead >> 6 {
            0 => {
                v[0] = sign_extend(u32::from((lead >> 4) & 3), 2);
                v[1] = sign_extend(u32::from((lead >> 2) & 3), 2);
                v[2] = sign_extend(u32::from(lead & 3), 2);
            }
            1 => {
                v[0] = sign_extend(u32::from(lead & 0x0f), 4);
                lead = self.u8();
                v[1] = sign_extend(u32::from(lead >> 4), 4);
                v[2] = sign_extend(u32::from(lead & 0x0f), 4);
            }
            2 => {
                v[0] = sign_extend(u32::from(lead & 0x3f), 6);
                lead = self.u8();
                v[1] = sign_extend(u32::from(lead & 0x3f), 6);
                lead = self.u8();
                v[2] = sign_extend(u32::from(lead & 0x3f), 6);
            }
            _ => {
                for slot in v.iter_mut().take(3) {
                    *slot = match lead & 3 {
                        0 => i64::from(self.u8() as i8),
                        1 => {
                            let (a, b) = (u16::from(self.u8()), u16::from(self.u8()));
                            i64::from((a | (b << 8)) as i16)
                        }
                        2 => {
                            let (a, b, c) = (
                                u32::from(self.u8()),
                                u32::from(self.u8()),
                                u32::from(self.u8()),
                            );
                            sign_extend(a | (b << 8) | (c << 16), 24)
                        }
                        _ => {
                            let (a, b, c, d) = (
                                u32::from(self.u8()),
                                u32::from(self.u8()),
                                u32::from(self.u8()),
                                u32::from(self.u8()),
                            );
                            i64::from((a | (b << 8) | (c << 16) | (d << 24)) as i32)
                        }
                    };
                    lead >>= 2;
                }
            }
        }
    }

    fn tag8_4s16_v1(&mut self, v: &mut [i64; 8]) {
        let mut selector = self.u8();
        let mut i = 0;
        while i < 4 {
            match selector & 3 {
                0 => v[i] = 0,
                1 => {
                    let c = self.u8();
                    v[i] = sign_extend(u32::from(c & 0x0f), 4);
                    i += 1;
                    selector >>= 2;
                    if i < 4 {
                        v[i] = sign_extend(u32::from(c >> 4), 4);
                    }
                }
                2 => v[i] = i64::from(self.u8() as i8),
                _ => {
                    let (a, b) = (u16::from(self.u8()), u16::from(self.u8()));
                    v[i] = i64::from((a | (b << 8)) as i16);
                }
            }
            selector >>= 2;
            i += 1;
        }
    }

    fn tag8_4s16_v2(&mut self, v: &mut [i64; 8]) {
        let mut selector = self.u8();
        let mut nibble = 0;
        let mut buffer: u8 = 0;
        for slot in v.iter_mut().take(4) {
            match selector & 3 {
                0 => *slot = 0,
                1 => {
                    if nibble == 0 {
                        buffer = self.u8();
                        *slot = sign_extend(u32::from(buffer >> 4), 4);
                        nibble = 1;
                    } else {
                        *slot = sign_extend(u32::from(buffer & 0x0f), 4);
                        nibble = 0;
                    }
                }
                2 => {
                    if nibble == 0 {
                        *slot = i64::from(self.u8() as i8);
                    } else {
                        let mut c = buffer << 4;
                        buffer = self.u8();
                        c |= buffer >> 4;
                        *slot = i64::from(c as i8);
                    }
                }
                _ => {
                    if nibble == 0 {
                        let (a, b) = (u16::from(self.u8()), u16::from(self.u8()));
                        *slot = i64::from(((a << 8) | b) as i16);
                    } else {
                        let (a, b) = (u16::from(self.u8()), self.u8());
                        *slot = i64::from(
                            ((u16::from(buffer) << 12) | (a << 4) | (u16::from(b) >> 4)) as i16,
                        );
                        buffer = b;
                    }
                }
            }
            selector >>= 2;
        }
    }

    fn tag8_8svb(&mut self, v: &mut [i64; 8], count: usize) {
        if count == 1 {
            v[0] = i64::from(self.svb());
        } else {
            let mut header = self.u8();
            for slot in v.iter_mut() {
                *slot = if header & 1 != 0 {
                    i64::from(self.svb())
                } else {
                    0
                };
                header >>= 1;
            }
        }
    }
}

fn zigzag(u: u32) -> i32 {
    ((u >> 1) as i32) ^ -((u & 1) as i32)
}

fn sign_extend(v: u32, bits: u32) -> i64 {
    let shift = 32 - bits;
    i64::from(((v << shift) as i32) >> shift)
}

/// Context a predictor may refer to besides the frame's own history.
struct Refs<'a> {
    hdr: &'a Header,
    motor0: Option<usize>,
    gps_home: &'a [i64],
    last_main_time: Option<i64>,
}

#[allow(clippy::too_many_arguments)]
fn predict(
    refs: &Refs<'_>,
    i: usize,
    predictor: u32,
    value: i64,
    current: &[i64],
    prev: Option<&[i64]>,
    prev2: Option<&[i64]>,
) -> Result<i64> {
    let p = |f: &dyn Fn(&[i64], &[i64]) -> i64| match prev {
        Some(a) => value + f(a, prev2.unwrap_or(a)),
        None => value,
    };
    Ok(match predictor {
        0 => value,
        1 => p(&|a, _| a[i]),
        2 => p(&|a, b| 2 * a[i] - b[i]),
        3 => p(&|a, b| (a[i] + b[i]) / 2), // i64 division truncates toward zero, as C's
        4 => value + refs.hdr.minthrottle,
        5 => match refs.motor0 {
            Some(m) if m < i => value + current[m],
            _ => return Err(QuadError::InvalidInput(
                "blackbox log: a field is predicted from motor[0], which is not logged before it"
                    .into(),
            )),
        },
        7 => value + refs.gps_home.first().copied().unwrap_or(0),
        256 => value + refs.gps_home.get(1).copied().unwrap_or(0),
        8 => value + 1500,
        9 => value + refs.hdr.vbatref,
        10 => value + refs.last_main_time.unwrap_or(0),
        11 => value + refs.hdr.motor_low,
        other => {
            return Err(QuadError::InvalidInput(format!(
                "blackbox log: unsupported field predictor {other}"
            )))
        }
    })
}

/// Decode one frame of definition `def` into `frame` (the reference's parseFrame).
#[allow(clippy::too_many_arguments)]
fn parse_frame(
    s: &mut Stream<'_>,
    def: &FrameDef,
    refs: &Refs<'_>,
    frame: &mut [i64],
    prev: Option<&[i64]>,
    prev2: Option<&[i64]>,
    skipped: i64,
    data_version: i64,
) -> Result<()> {
    let n = def.len().min(frame.len());
    let mut i = 0;
    let mut vals = [0i64; 8];
    while i < n {
        let pred = def.predictor.get(i).copied().unwrap_or(0);
        if pred == 6 {
            frame[i] = skipped + 1 + prev.map_or(0, |a| a[i]);
            i += 1;
            continue;
        }
        let enc = def.encoding.get(i).copied().unwrap_or(0);
        let group = match enc {
            8 => {
                s.align();
                if data_version < 2 {
                    s.tag8_4s16_v1(&mut vals);
                } else {
                    s.tag8_4s16_v2(&mut vals);
                }
                4
            }
            7 => {
                s.align();
                s.tag2_3s32(&mut vals);
                3
            }
            6 => {
                s.align();
                let mut j = i + 1;
                while j < i + 8 && j < n && def.encoding.get(j) == Some(&6) {
                    j += 1;
                }
                let count = j - i;
                s.tag8_8svb(&mut vals, count);
                count
            }
            _ => 0,
        };
        if group > 0 {
            for &v in vals.iter().take(group) {
                if i >= n {
                    break;
                }
                let pr = def.predictor.get(i).copied().unwrap_or(0);
                frame[i] = predict(refs, i, pr, v, frame, prev, prev2)?;
                i += 1;
            }
            continue;
        }
        let raw: i64 = match enc {
            0 => {
                s.align();
                i64::from(s.svb())
            }
            1 => {
                s.align();
                i64::from(s.uvb())
            }
            3 => {
                s.align();
                -sign_extend(s.uvb() & 0x3fff, 14)
            }
            4 => i64::from(s.elias_delta_u32()),
            5 => i64::from(zigzag(s.elias_delta_u32())),
            9 => 0,
            10 => i64::from(s.elias_gamma_u32()),
            11 => i64::from(zigzag(s.elias_gamma_u32())),
            other => {
                return Err(QuadError::InvalidInput(format!(
                    "blackbox log: unsupported field encoding {other}"
                )))
            }
        };
        let v = predict(refs, i, pred, raw, frame, prev, prev2)?;
        let signed = def.signed.get(i).copied().unwrap_or(false);
        frame[i] = if signed {
            i64::from(v as i32)
        } else {
            i64::from(v as u32)
        };
        i += 1;
    }
    s.align();
    Ok(())
}

fn is_marker(c: u8) -> bool {
    matches!(c, b'I' | b'P' | b'G' | b'H' | b'E' | b'S')
}

/// Decode log number `index` (0-based) of the blackbox file `data`.
pub fn decode(data: &[u8], index: usize) -> Result<BlackboxLog> {
    let starts = log_starts(data);
    if starts.is_empty() {
        return Err(QuadError::InvalidInput(
            "not a blackbox log: no 'H Product:Blackbox flight data recorder' header".into(),
        ));
    }
    if index >= starts.len() {
        return Err(QuadError::InvalidInput(format!(
            "log_index {} is out of range: the file holds {} log(s)",
            index + 1,
            starts.len()
        )));
    }
    let start = starts[index];
    let end = starts.get(index + 1).copied().unwrap_or(data.len());
    let (hdr, data_start) = parse_header(data, start, end)?;
    let n = hdr.i.names.len();
    let idx = |name: &str| hdr.i.names.iter().position(|x| x == name);
    let (Some(i_iter), Some(i_time)) = (idx("loopIteration"), idx("time")) else {
        return Err(QuadError::InvalidInput(
            "blackbox log: the main frame lacks loopIteration or time".into(),
        ));
    };
    let motor0 = idx("motor[0]");
    let mut out = BlackboxLog {
        names: std::iter::once("time".to_string())
            .chain(hdr.i.names.iter().cloned())
            .collect(),
        bytes_total: end - data_start,
        ..Default::default()
    };
    let mut s = Stream {
        d: data,
        pos: data_start,
        end,
        bit: 7,
        eof: false,
    };
    // skip any garbage before the first frame
    while s.pos < s.end && !is_marker(data[s.pos]) {
        s.pos += 1;
    }
    let mut current = vec![0i64; n];
    let mut prev: Option<Vec<i64>> = None;
    let mut prev2: Option<Vec<i64>> = None;
    let mut slow = vec![0i64; hdr.s.len().min(MAX_FIELDS)];
    let mut gps = vec![0i64; hdr.g.len().min(MAX_FIELDS)];
    let mut home_new = vec![0i64; hdr.h.len().min(MAX_FIELDS)];
    let mut home = vec![0i64; hdr.h.len().min(MAX_FIELDS)];
    let mut valid = false;
    let mut last_iter: Option<i64> = None;
    let mut last_time: Option<i64> = None;
    let mut rollover: i64 = 0;
    let mut pending_resume: Option<(i64, i64)> = None;
    loop {
        if s.pos >= s.end {
            break;
        }
        let command = data[s.pos];
        s.pos += 1;
        if !is_marker(command) {
            valid = false;
            continue;
        }
        let frame_start = s.pos;
        s.eof = false;
        s.bit = 7;
        let mut event_ok = true;
        let mut log_end = false;
        let mut skipped = 0;
        let parsed: Result<()> = {
            let refs = Refs {
                hdr: &hdr,
                motor0,
                gps_home: &home,
                last_main_time: prev.as_ref().map(|p| p[i_time]),
            };
            match command {
                b'I' => parse_frame(
                    &mut s,
                    &hdr.i,
                    &refs,
                    &mut current,
                    prev.as_deref(),
                    prev.as_deref(),
                    0,
                    hdr.data_version,
                ),
                b'P' => {
                    if let Some(li) = last_iter {
                        let mut k = li + 1;
                        while !should_have_frame(&hdr, k) && skipped < MAX_ITERATION_JUMP {
                            skipped += 1;
                            k += 1;
                        }
                    }
                    parse_frame(
                        &mut s,
                        &hdr.p,
                        &refs,
                        &mut current,
                        prev.as_deref(),
                        prev2.as_deref(),
                        skipped,
                        hdr.data_version,
                    )
                }
                b'S' => parse_frame(
                    &mut s,
                    &hdr.s,
                    &refs,
                    &mut slow,
                    None,
                    None,
                    0,
                    hdr.data_version,
                ),
                b'G' => parse_frame(
                    &mut s,
                    &hdr.g,
                    &refs,
                    &mut gps,
                    None,
                    None,
                    0,
                    hdr.data_version,
                ),
                b'H' => parse_frame(
                    &mut s,
                    &hdr.h,
                    &refs,
                    &mut home_new,
                    None,
                    None,
                    0,
                    hdr.data_version,
                ),
                _ => {
                    // event frame
                    match s.byte() {
                        0 | 15 | 40 => {
                            s.uvb();
                        }
                        13 => {
                            if s.u8() > 127 {
                                for _ in 0..4 {
                                    s.byte();
                                }
                            } else {
                                s.svb();
                            }
                        }
                        14 => {
                            let it = i64::from(s.uvb());
                            let t = i64::from(s.uvb()) + rollover;
                            pending_resume = Some((it, t));
                        }
                        30 => {
                            s.uvb();
                            s.uvb();
                        }
                        255 => {
                            let msg = b"End of log\0";
                            if s.pos + msg.len() <= s.end && &data[s.pos..s.pos + msg.len()] == msg
                            {
                                s.pos += msg.len();
                                log_end = true;
                            } else {
                                event_ok = false;
                            }
                        }
                        _ => event_ok = false,
                    }
                    Ok(())
                }
            }
        };
        parsed?;
        let size = s.pos.saturating_sub(frame_start);
        let premature = s.eof;
        let next_ok = if log_end || s.pos >= s.end {
            !premature
        } else {
            is_marker(data[s.pos])
        };
        if size > MAX_FRAME_LEN || !next_ok {
            // corrupt: resynchronise from the byte after this frame's marker; main frames wait for an I-frame
            valid = false;
            out.corrupt_frames += 1;
            s.pos = frame_start;
            s.eof = false;
            continue;
        }
        match command {
            b'I' | b'P' => {
                // 32-bit time counter rollover
                let mut t = current[i_time];
                if let Some(lt) = last_time {
                    if (t as u32) < (lt as u32)
                        && (t as u32).wrapping_sub(lt as u32) < MAX_TIME_JUMP as u32
                    {
                        rollover += 1 << 32;
                    }
                }
                t = i64::from(t as u32) + rollover;
                current[i_time] = t;
                let it = current[i_iter];
                let in_sequence = match (last_iter, last_time) {
                    (Some(li), Some(lt)) => {
                        let iu = i64::from(it as u32);
                        iu >= li
                            && iu < li + MAX_ITERATION_JUMP
                            && t >= lt
                            && t < lt + MAX_TIME_JUMP
                    }
                    _ => true,
                };
                if command == b'I' {
                    if last_iter.is_some() && !in_sequence {
                        valid = false;
                        prev = None;
                        prev2 = None;
                        out.corrupt_frames += 1;
                    } else {
                        valid = true;
                    }
                } else if valid && !in_sequence {
                    valid = false;
                    prev = None;
                    prev2 = None;
                    out.corrupt_frames += 1;
                }
                if valid {
                    last_iter = Some(i64::from(it as u32));
                    last_time = Some(t);
                    out.values.push(t);
                    out.values.extend_from_slice(&current);
                    out.frames += 1;
                    if command == b'I' {
                        prev = Some(current.clone());
                        prev2 = Some(current.clone());
                    } else {
                        prev2 = prev.take();
                        prev = Some(current.clone());
                    }
                }
            }
            b'H' => home.clone_from(&home_new),
            b'E' => {
                if event_ok {
                    if let Some((it, t)) = pending_resume.take() {
                        last_iter = Some(it);
                        last_time = Some(t);
                        out.resumes += 1;
                    }
                }
                if log_end {
                    out.ended = true;
                    break;
                }
            }
            _ => {}
        }
    }
    out.bytes_read = s.pos.min(end) - data_start;
    Ok(out)
}

fn should_have_frame(h: &Header, k: i64) -> bool {
    (k % h.i_interval + h.p_num - 1) % h.p_denom < h.p_num
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variable_byte_and_zigzag() {
        let d = [0x96u8, 0x01, 0x03];
        let mut s = Stream {
            d: &d,
            pos: 0,
            end: 3,
            bit: 7,
            eof: false,
        };
        assert_eq!(s.uvb(), 150);
        assert_eq!(s.svb(), -2);
        assert_eq!(zigzag(1), -1);
        assert_eq!(zigzag(4), 2);
        assert_eq!(sign_extend(0b11, 2), -1);
        assert_eq!(sign_extend(0x7f, 8), 127);
    }

    #[test]
    fn tag2_3s32_small_fields() {
        // selector 0: three 2-bit fields 1, -1, 0
        let d = [0b00_01_11_00u8];
        let mut s = Stream {
            d: &d,
            pos: 0,
            end: 1,
            bit: 7,
            eof: false,
        };
        let mut v = [0i64; 8];
        s.tag2_3s32(&mut v);
        assert_eq!(&v[..3], &[1, -1, 0]);
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        assert!(decode(b"nothing here", 0).is_err());
        let mut d = LOG_MARKER.to_vec();
        d.extend_from_slice(b"\nH Field I name:loopIteration,time\nI\xff\xff\xff");
        assert!(decode(&d, 0).is_err()); // no predictor/encoding headers
        assert!(decode(&d, 3).is_err());
    }
}
