//! One FMU instance: its model, FMI state, simulation clock, saved FMU states and their serialised form.

use crate::logging::Logger;
use crate::model::{self, Model};
use crate::resources::{Kind, ModelSpec};
use crate::state_machine::State;

/// Tolerance, in ticks (of the communication step for continuous models), for two times to count as the same:
/// it absorbs the master's floating-point rounding of times (sums of steps), far below a tick.
const TIME_TOLERANCE: f64 = 1e-6;

pub struct Instance {
    pub log: Logger,
    pub state: State,
    pub kind: Kind,
    pub model: Box<dyn Model>,
    pub start_time: f64,
    pub stop_time: Option<f64>,
    /// Current simulation time (s): the end of the last step, as the master computed it.
    now: f64,
    /// Sampled models: the index j of the next tick not yet run; tick j is at `start_time + j * dt`.
    next_tick: u64,
    /// Sampled models: the output of the last tick run, held until the next tick.
    held: Option<f64>,
    /// FMU states handed out by `fmi2GetFMUstate`/`fmi2DeSerializeFMUstate`, owned here so `fmi2FreeInstance`
    /// releases any the importer forgot. Boxed so each keeps its address (the handle) while the Vec grows.
    #[allow(clippy::vec_box)]
    saved: Vec<Box<Snapshot>>,
}

/// A saved FMU state (`fmi2FMUstate` points at one of these).
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    kind: Kind,
    fsm: State,
    start_time: f64,
    stop_time: Option<f64>,
    now: f64,
    next_tick: u64,
    held: Option<f64>,
    inputs: Vec<f64>,
    state: Vec<f64>,
}

const MAGIC: &[u8; 8] = b"QFMUST02";

impl Instance {
    pub fn new(spec: &ModelSpec, log: Logger) -> Result<Instance, String> {
        Ok(Instance {
            log,
            state: State::Instantiated,
            kind: spec.kind,
            model: model::build(spec)?,
            start_time: 0.0,
            stop_time: None,
            now: 0.0,
            next_tick: 0,
            held: None,
            saved: Vec::new(),
        })
    }

    /// Current simulation time (s).
    pub fn time(&self) -> f64 {
        self.now
    }

    /// The tick of a sampled model, None for a continuous one.
    fn dt(&self) -> Option<f64> {
        self.model.timing().dt()
    }

    /// How far apart two times near `t` may be and still count as equal (s); `scale` is a tick or a step.
    fn tolerance(scale: f64, t: f64) -> f64 {
        TIME_TOLERANCE * scale + 8.0 * f64::EPSILON * t.abs()
    }

    /// Log an error and enter the error state (the standard's meaning of returning `fmi2Error`).
    pub fn fail(&mut self, message: &str) {
        self.log.error(message);
        if self.state != State::Fatal {
            self.state = State::Error;
        }
    }

    /// `fmi2Reset`: as freshly instantiated, keeping the logger settings.
    pub fn reset(&mut self) {
        self.model.reset();
        self.state = State::Instantiated;
        self.start_time = 0.0;
        self.stop_time = None;
        self.now = 0.0;
        self.next_tick = 0;
        self.held = None;
    }

    pub fn setup_experiment(&mut self, start: f64, stop: Option<f64>) -> Result<(), String> {
        if !start.is_finite() {
            return Err(format!("startTime must be finite, got {start}"));
        }
        if let Some(stop) = stop {
            if stop.is_nan() || stop < start {
                return Err(format!(
                    "stopTime ({stop}) must not be before startTime ({start})"
                ));
            }
        }
        self.start_time = start;
        self.stop_time = stop;
        self.now = start;
        Ok(())
    }

    /// Value reference -> input index, or a message saying why it cannot be set.
    pub fn input_index(&self, vr: u32) -> Result<usize, String> {
        let names = self.model.variable_names();
        let i = vr as usize;
        if i < self.model.n_inputs() {
            Ok(i)
        } else if i < names.len() {
            Err(format!(
                "'{}' (value reference {vr}) is an output and cannot be set",
                names[i]
            ))
        } else {
            Err(self.unknown_vr(vr))
        }
    }

    pub fn unknown_vr(&self, vr: u32) -> String {
        let names = self.model.variable_names();
        let list: Vec<String> = names
            .iter()
            .enumerate()
            .map(|(i, n)| format!("{i}={n}"))
            .collect();
        format!(
            "unknown Real value reference {vr} (this {} has {})",
            self.kind.name(),
            list.join(", ")
        )
    }

    pub fn get_real(&mut self, vr: u32) -> Result<f64, String> {
        let n_in = self.model.n_inputs();
        match vr as usize {
            i if i < n_in => Ok(self.model.input(i)),
            i if i == n_in => Ok(match self.held {
                // A sampled model between ticks shows what its last tick computed.
                Some(u) if !self.at_tick() => u,
                _ => self.model.output(),
            }),
            _ => Err(self.unknown_vr(vr)),
        }
    }

    /// The input index `value` may be written to, or why not.
    pub fn check_input(&self, vr: u32, value: f64) -> Result<usize, String> {
        let i = self.input_index(vr)?;
        if !value.is_finite() {
            return Err(format!(
                "'{}' (value reference {vr}) set to {value}: inputs must be finite, nothing was set",
                self.model.variable_names()[i]
            ));
        }
        Ok(i)
    }

    pub fn set_real(&mut self, vr: u32, value: f64) -> Result<(), String> {
        let i = self.check_input(vr, value)?;
        self.model.set_input(i, value);
        Ok(())
    }

    /// Whether the current time is the next tick of a sampled model (whose output then includes the inputs just
    /// set); always true of a continuous model.
    fn at_tick(&self) -> bool {
        match self.dt() {
            Some(dt) => {
                let t = self.start_time + self.next_tick as f64 * dt;
                t - self.now <= Self::tolerance(dt, t)
            }
            None => true,
        }
    }

    /// `fmi2DoStep`: advance from `t` to `t + h` with the inputs held. A sampled model runs every tick in
    /// [t, t + h) (a tick at t + h is left for the next step, so inputs set there count), a continuous one is
    /// integrated exactly over `h`.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        if !(h.is_finite() && h > 0.0) {
            return Err(format!(
                "communicationStepSize must be positive and finite, got {h}"
            ));
        }
        let now = self.now;
        let scale = self.dt().unwrap_or(h);
        if !t.is_finite() || (t - now).abs() > 1e3 * Self::tolerance(scale, now) {
            return Err(format!(
                "currentCommunicationPoint is {t} s but the FMU is at {now} s"
            ));
        }
        let end = t + h;
        if let Some(stop) = self.stop_time {
            if end - stop > Self::tolerance(scale, stop) {
                return Err(format!(
                    "the step would end at {end} s, past stopTime {stop} s"
                ));
            }
        }
        match self.dt() {
            Some(dt) => {
                // Ticks j with start + j dt < end (beyond rounding): j < ceil((end - start - tol) / dt).
                let due = ((end - self.start_time - Self::tolerance(dt, end)) / dt).ceil();
                let due = due.max(0.0);
                if due - self.next_tick as f64 > u32::MAX as f64 {
                    return Err(format!(
                        "communicationStepSize {h} s is more than {} ticks of {dt} s",
                        u32::MAX
                    ));
                }
                for _ in self.next_tick..due as u64 {
                    self.held = Some(self.model.output());
                    self.model.advance(dt)?;
                }
                self.next_tick = self.next_tick.max(due as u64);
            }
            None => self.model.advance(h)?,
        }
        self.now = end;
        Ok(())
    }

    pub fn snapshot(&self) -> Snapshot {
        let n_in = self.model.n_inputs();
        Snapshot {
            kind: self.kind,
            fsm: self.state,
            start_time: self.start_time,
            stop_time: self.stop_time,
            now: self.now,
            next_tick: self.next_tick,
            held: self.held,
            inputs: (0..n_in).map(|i| self.model.input(i)).collect(),
            state: self.model.state(),
        }
    }

    pub fn restore(&mut self, s: &Snapshot) -> Result<(), String> {
        self.check_fits(s)?;
        self.model.set_state(&s.state)?;
        for (i, &v) in s.inputs.iter().enumerate() {
            self.model.set_input(i, v);
        }
        self.state = s.fsm;
        self.start_time = s.start_time;
        self.stop_time = s.stop_time;
        self.now = s.now;
        self.next_tick = s.next_tick;
        self.held = s.held;
        Ok(())
    }

    fn check_fits(&self, s: &Snapshot) -> Result<(), String> {
        if s.kind != self.kind
            || s.inputs.len() != self.model.n_inputs()
            || s.state.len() != self.model.state_len()
        {
            return Err(format!(
                "the FMU state belongs to a different model ({} with {} states, this is a {} with {})",
                s.kind.name(),
                s.state.len(),
                self.kind.name(),
                self.model.state_len()
            ));
        }
        Ok(())
    }

    /// Keep `s` and return the opaque pointer handed to the importer; `reuse` overwrites a state already owned.
    pub fn store(
        &mut self,
        s: Snapshot,
        reuse: *mut std::ffi::c_void,
    ) -> Result<*mut std::ffi::c_void, String> {
        if !reuse.is_null() {
            let slot = self.find(reuse)?;
            *self.saved[slot] = s;
            return Ok(reuse);
        }
        let boxed = Box::new(s);
        let ptr = &*boxed as *const Snapshot as *mut std::ffi::c_void;
        self.saved.push(boxed);
        Ok(ptr)
    }

    fn find(&self, ptr: *mut std::ffi::c_void) -> Result<usize, String> {
        self.saved
            .iter()
            .position(|b| std::ptr::eq(&**b, ptr as *const Snapshot))
            .ok_or_else(|| {
                "unknown FMU state (not made by this instance, or already freed)".to_string()
            })
    }

    pub fn saved(&self, ptr: *mut std::ffi::c_void) -> Result<&Snapshot, String> {
        Ok(&self.saved[self.find(ptr)?])
    }

    pub fn free_saved(&mut self, ptr: *mut std::ffi::c_void) -> Result<(), String> {
        let i = self.find(ptr)?;
        self.saved.swap_remove(i);
        Ok(())
    }

    /// Parse a serialised FMU state made by `Snapshot::serialize` of an instance of the same model.
    pub fn deserialize(&self, bytes: &[u8]) -> Result<Snapshot, String> {
        let s = Snapshot::deserialize(bytes)?;
        self.check_fits(&s)?;
        Ok(s)
    }
}

/// The state a snapshot may restore from its code: any but a step in progress (steps run synchronously) or fatal.
fn state_from_code(c: u8) -> Option<State> {
    State::from_code(c).filter(|s| !matches!(s, State::StepInProgress | State::Fatal))
}

impl Snapshot {
    /// Layout (little endian): magic, kind u8, fsm u8, has_stop u8, has_held u8, n_inputs u32, n_state u32,
    /// next_tick u64, start f64, stop f64, now f64, held f64, inputs, state.
    pub fn serialize(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.serialized_size());
        out.extend_from_slice(MAGIC);
        out.push(match self.kind {
            Kind::Controller => 0,
            Kind::Plant => 1,
        });
        out.push(self.fsm as u8);
        out.push(self.stop_time.is_some() as u8);
        out.push(self.held.is_some() as u8);
        out.extend_from_slice(&(self.inputs.len() as u32).to_le_bytes());
        out.extend_from_slice(&(self.state.len() as u32).to_le_bytes());
        out.extend_from_slice(&self.next_tick.to_le_bytes());
        for v in [
            self.start_time,
            self.stop_time.unwrap_or(0.0),
            self.now,
            self.held.unwrap_or(0.0),
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in self.inputs.iter().chain(&self.state) {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    pub fn serialized_size(&self) -> usize {
        Self::HEADER + 8 * (self.inputs.len() + self.state.len())
    }

    const HEADER: usize = 8 + 4 + 8 + 8 + 32;

    pub fn deserialize(bytes: &[u8]) -> Result<Snapshot, String> {
        const HEADER: usize = Snapshot::HEADER;
        let bad = |what: &str| Err(format!("serialized FMU state rejected: {what}"));
        if bytes.len() < HEADER || &bytes[..8] != MAGIC {
            return bad("not made by this FMU (bad header)");
        }
        let u32_at =
            |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap_or([0; 4])) as usize;
        let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().unwrap_or([0; 8]));
        let f64_at = |o: usize| f64::from_bits(u64_at(o));
        let kind = match bytes[8] {
            0 => Kind::Controller,
            1 => Kind::Plant,
            _ => return bad("unknown model kind"),
        };
        let Some(fsm) = state_from_code(bytes[9]) else {
            return bad("unknown FMI state");
        };
        let (n_in, n_x) = (u32_at(12), u32_at(16));
        if n_in
            .checked_add(n_x)
            .and_then(|n| n.checked_mul(8))
            .and_then(|n| n.checked_add(HEADER))
            != Some(bytes.len())
        {
            return bad("wrong length");
        }
        let values: Vec<f64> = (0..n_in + n_x).map(|i| f64_at(HEADER + 8 * i)).collect();
        let (start, stop, now, held) = (f64_at(28), f64_at(36), f64_at(44), f64_at(52));
        if values
            .iter()
            .chain([&start, &stop, &now, &held])
            .any(|v| !v.is_finite())
        {
            return bad("non-finite value");
        }
        Ok(Snapshot {
            kind,
            fsm,
            start_time: start,
            stop_time: (bytes[10] != 0).then_some(stop),
            now,
            next_tick: u64_at(20),
            held: (bytes[11] != 0).then_some(held),
            inputs: values[..n_in].to_vec(),
            state: values[n_in..].to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serialization_round_trips_and_rejects_garbage() {
        let s = Snapshot {
            kind: Kind::Plant,
            fsm: State::StepComplete,
            start_time: 0.5,
            stop_time: Some(2.0),
            now: 0.5425,
            next_tick: 43,
            held: Some(-0.125),
            inputs: vec![1.0, -0.25],
            state: vec![0.1, 0.2, 0.3],
        };
        let bytes = s.serialize();
        assert_eq!(bytes.len(), s.serialized_size());
        assert_eq!(Snapshot::deserialize(&bytes).unwrap(), s);
        assert!(Snapshot::deserialize(&bytes[..bytes.len() - 1]).is_err());
        assert!(Snapshot::deserialize(b"garbage").is_err());
        let mut bad = bytes.clone();
        bad[9] = 99;
        assert!(Snapshot::deserialize(&bad).is_err());
        let mut nan = bytes;
        let o = nan.len() - 8;
        nan[o..].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(Snapshot::deserialize(&nan)
            .unwrap_err()
            .contains("non-finite"));
    }
}
