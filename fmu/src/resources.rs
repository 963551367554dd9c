//! Reading the FMU's `resources/`: the resource-location URI given to `fmi2Instantiate` and the model file
//! `resources/model.txt` that says which model (controller or plant) this binary runs and its coefficients.
//!
//! `model.txt` is line oriented, `#` starts a comment, each line is a key followed by whitespace-separated values:
//!
//! ```text
//! quadfmu 2
//! kind controller        # or: plant
//! guid {8c4e...}
//! time discrete          # x+ = a x + b u every dt; or (plants only) continuous: x' = a x + b u, no dt
//! dt 0.001               # discrete only: the tick (s)
//! states 6               # n
//! inputs 1               # m: 1 for a controller (error), 2 for a plant (command, disturbance)
//! a ...                  # n*n, row-major
//! b ...                  # n*m, row-major
//! c ...                  # n
//! d ...                  # m
//! u_min -inf             # controller only: output limits
//! u_max inf
//! ```
//! Numbers are written with Python's `repr`, which Rust parses back to the same `f64` bit for bit.

use nalgebra::DMatrix;
use quadcore::lti::{StateSpace, TimeBase};
use std::path::PathBuf;

/// Name of the model file inside `resources/`.
pub const MODEL_FILE: &str = "model.txt";
/// Version of the model-file format this binary reads.
pub const FORMAT_VERSION: u32 = 2;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Controller,
    Plant,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Controller => "controller",
            Kind::Plant => "plant",
        }
    }
}

/// A model read from `model.txt`: its state-space description (A n x n, B n x inputs, C 1 x n, D 1 x inputs;
/// discrete models tick every `dt` s at start + j dt and hold their output between ticks, continuous ones are
/// integrated exactly over any step with the inputs held) and a controller's output limits.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelSpec {
    pub kind: Kind,
    pub guid: String,
    pub model: StateSpace,
    pub u_min: f64,
    pub u_max: f64,
}

/// Turn an FMI resource location (`file:///dir/resources`, `file:/dir`, `file://localhost/dir`, percent-encoded
/// or not) into a directory path.
pub fn uri_to_path(uri: &str) -> Result<PathBuf, String> {
    let rest = uri
        .strip_prefix("file://")
        .or_else(|| uri.strip_prefix("file:"))
        .ok_or_else(|| format!("fmuResourceLocation must be a file URI, got {uri:?}"))?;
    // `file://host/path`: only an empty host or localhost names this machine.
    let rest = if uri.starts_with("file://") && !rest.starts_with('/') {
        rest.strip_prefix("localhost")
            .filter(|r| r.starts_with('/'))
            .ok_or_else(|| format!("fmuResourceLocation names a remote host: {uri:?}"))?
    } else {
        rest
    };
    let decoded = percent_decode(rest)?;
    // Windows: `file:///C:/dir` -> `C:/dir`.
    #[cfg(windows)]
    let decoded = {
        let b = decoded.as_bytes();
        if b.len() >= 3 && b[0] == b'/' && b[2] == b':' {
            decoded[1..].to_string()
        } else {
            decoded
        }
    };
    if decoded.is_empty() {
        return Err(format!("fmuResourceLocation has an empty path: {uri:?}"));
    }
    Ok(PathBuf::from(decoded))
}

fn percent_decode(s: &str) -> Result<String, String> {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = bytes
                .get(i + 1..i + 3)
                .and_then(|h| std::str::from_utf8(h).ok())
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| format!("bad percent escape at byte {i} of {s:?}"))?;
            out.push(hex);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out)
        .map_err(|_| format!("resource location is not UTF-8 after decoding: {s:?}"))
}

/// Read and check `model.txt` in the resource directory.
pub fn load(dir: &std::path::Path) -> Result<ModelSpec, String> {
    let path = dir.join(MODEL_FILE);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    parse(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// Parse the text of `model.txt`.
pub fn parse(text: &str) -> Result<ModelSpec, String> {
    let mut fields: Vec<(&str, Vec<&str>, usize)> = Vec::new();
    for (lineno, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut tokens = line.split_whitespace();
        let key = tokens.next().unwrap_or("");
        if fields.iter().any(|(k, _, _)| *k == key) {
            return Err(format!("line {}: key {key:?} given twice", lineno + 1));
        }
        fields.push((key, tokens.collect(), lineno + 1));
    }
    let get = |key: &str| -> Result<&Vec<&str>, String> {
        fields
            .iter()
            .find(|(k, _, _)| *k == key)
            .map(|(_, v, _)| v)
            .ok_or_else(|| format!("missing key {key:?}"))
    };
    let one = |key: &str| -> Result<&str, String> {
        match get(key)?.as_slice() {
            [v] => Ok(*v),
            v => Err(format!(
                "key {key:?} needs exactly one value, got {}",
                v.len()
            )),
        }
    };
    let num = |key: &str| -> Result<f64, String> {
        let v = one(key)?;
        v.parse::<f64>()
            .map_err(|_| format!("key {key:?}: {v:?} is not a number"))
    };
    let count = |key: &str| -> Result<usize, String> {
        let v = one(key)?;
        v.parse::<usize>()
            .map_err(|_| format!("key {key:?}: {v:?} is not a non-negative integer"))
    };
    let vector = |key: &str, len: usize| -> Result<Vec<f64>, String> {
        let vals = get(key)?;
        if vals.len() != len {
            return Err(format!(
                "key {key:?} needs {len} values, got {}",
                vals.len()
            ));
        }
        vals.iter()
            .enumerate()
            .map(|(i, v)| match v.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => Err(format!(
                    "key {key:?}: value {i} ({v:?}) is not a finite number"
                )),
            })
            .collect()
    };

    let version = one("quadfmu")?;
    if version.parse::<u32>().ok() != Some(FORMAT_VERSION) {
        return Err(format!(
            "format version {version:?}, this binary reads version {FORMAT_VERSION}"
        ));
    }
    for (key, _, lineno) in &fields {
        const KNOWN: [&str; 13] = [
            "quadfmu", "kind", "guid", "time", "dt", "states", "inputs", "a", "b", "c", "d",
            "u_min", "u_max",
        ];
        if !KNOWN.contains(key) {
            return Err(format!("line {lineno}: unknown key {key:?}"));
        }
    }
    let kind = match one("kind")? {
        "controller" => Kind::Controller,
        "plant" => Kind::Plant,
        k => return Err(format!("kind must be 'controller' or 'plant', got {k:?}")),
    };
    let guid = one("guid")?.to_string();
    let time = match (one("time")?, kind) {
        ("discrete", _) => {
            let dt = num("dt")?;
            if !(dt.is_finite() && dt > 0.0) {
                return Err(format!("dt must be positive and finite, got {dt}"));
            }
            TimeBase::Discrete(dt)
        }
        ("continuous", Kind::Plant) => {
            if get("dt").is_ok() {
                return Err("dt is for discrete models only".into());
            }
            TimeBase::Continuous
        }
        ("continuous", Kind::Controller) => {
            return Err("a controller must be discrete ('time discrete')".into())
        }
        (t, _) => {
            return Err(format!(
                "time must be 'discrete' or 'continuous', got {t:?}"
            ))
        }
    };
    let n = count("states")?;
    let m = count("inputs")?;
    let want_m = match kind {
        Kind::Controller => 1,
        Kind::Plant => 2,
    };
    if m != want_m {
        return Err(format!(
            "a {} has {want_m} input(s), model file says {m}",
            kind.name()
        ));
    }
    let (u_min, u_max) = match kind {
        Kind::Controller => (num("u_min")?, num("u_max")?),
        Kind::Plant => {
            if get("u_min").is_ok() || get("u_max").is_ok() {
                return Err("u_min/u_max are for controllers only".into());
            }
            (f64::NEG_INFINITY, f64::INFINITY)
        }
    };
    if u_min.is_nan() || u_max.is_nan() || u_min > u_max {
        return Err(format!(
            "need u_min <= u_max, got u_min={u_min}, u_max={u_max}"
        ));
    }
    let model = StateSpace::new(
        DMatrix::from_row_slice(n, n, &vector("a", n * n)?),
        DMatrix::from_row_slice(n, m, &vector("b", n * m)?),
        DMatrix::from_row_slice(1, n, &vector("c", n)?),
        DMatrix::from_row_slice(1, m, &vector("d", m)?),
        time,
    )
    .map_err(|e| e.to_string())?;
    Ok(ModelSpec {
        kind,
        guid,
        model,
        u_min,
        u_max,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const CONTROLLER: &str =
        "quadfmu 2\nkind controller\nguid {abc}\ntime discrete\ndt 0.001\nstates 2\ninputs 1\n\
        a 0.5 0.1 0 0.25 # comment\nb 1 0\nc 0.1 0.2\nd 0.3\nu_min -inf\nu_max 2.5\n";

    #[test]
    fn parses_a_controller() {
        let m = parse(CONTROLLER).unwrap();
        assert_eq!(m.kind, Kind::Controller);
        assert_eq!((m.model.order(), m.model.inputs()), (2, 1));
        assert_eq!(m.model.time(), TimeBase::Discrete(0.001));
        assert_eq!(m.model.a_row_major(), vec![0.5, 0.1, 0.0, 0.25]);
        assert_eq!(m.u_min, f64::NEG_INFINITY);
        assert_eq!(m.u_max, 2.5);
        assert_eq!(m.guid, "{abc}");
    }

    #[test]
    fn parses_a_continuous_plant() {
        let p = "quadfmu 2\nkind plant\nguid g\ntime continuous\nstates 1\ninputs 2\na -2\nb 1 1\nc 1\nd 0 0\n";
        assert_eq!(parse(p).unwrap().model.time(), TimeBase::Continuous);
        let with_dt = p.replace("states", "dt 0.001\nstates");
        assert!(parse(&with_dt)
            .unwrap_err()
            .contains("discrete models only"));
    }

    #[test]
    fn round_trips_python_repr() {
        let x = 0.1f64 + 0.2;
        let text = CONTROLLER.replace("d 0.3", &format!("d {x:?}"));
        assert_eq!(
            parse(&text).unwrap().model.feedthrough().to_bits(),
            x.to_bits()
        );
    }

    #[test]
    fn rejects_bad_files() {
        for (bad, what) in [
            (CONTROLLER.replace("b 1 0", "b 1"), "needs 2 values"),
            (
                CONTROLLER.replace("quadfmu 2", "quadfmu 1"),
                "format version",
            ),
            (
                CONTROLLER.replace("dt 0.001", "dt -1"),
                "dt must be positive",
            ),
            (CONTROLLER.replace("c 0.1 0.2", "c 0.1 nan"), "not a finite"),
            (
                CONTROLLER.replace("time discrete", "time continuous"),
                "must be discrete",
            ),
            (
                CONTROLLER.replace("time discrete", "time later"),
                "time must be",
            ),
            (
                CONTROLLER.replace("kind controller", "kind robot"),
                "kind must be",
            ),
            (
                CONTROLLER.replace("u_min -inf", "u_min 10"),
                "u_min <= u_max",
            ),
            (CONTROLLER.replace("inputs 1", "inputs 2"), "1 input"),
            (format!("{CONTROLLER}extra 1\n"), "unknown key"),
            (format!("{CONTROLLER}dt 1\n"), "given twice"),
            (
                CONTROLLER.replace("guid {abc}\n", ""),
                "missing key \"guid\"",
            ),
        ] {
            let err = parse(&bad).unwrap_err();
            assert!(err.contains(what), "{err} should mention {what}");
        }
    }

    #[test]
    fn decodes_file_uris() {
        assert_eq!(
            uri_to_path("file:///tmp/a%20b/res").unwrap(),
            PathBuf::from("/tmp/a b/res")
        );
        assert_eq!(
            uri_to_path("file:/tmp/a b/").unwrap(),
            PathBuf::from("/tmp/a b/")
        );
        assert_eq!(
            uri_to_path("file://localhost/x").unwrap(),
            PathBuf::from("/x")
        );
        assert!(uri_to_path("http://x/y").is_err());
        assert!(uri_to_path("file://server/share")
            .unwrap_err()
            .contains("remote host"));
        assert!(uri_to_path("file:///bad%2").is_err());
        assert!(uri_to_path("file:///bad%zz").is_err());
    }
}
