//! The FMI 2.0 co-simulation state machine (standard section 4.2.4): which function may be called in which state.

/// Declares [`State`] with its names and the list of every state, from one list.
macro_rules! states {
    ($($state:ident => $name:literal),* $(,)?) => {
        /// States of a co-simulation slave. `StepInProgress` and `StepCanceled` never occur: `fmi2DoStep` runs
        /// synchronously, but they are kept so the table below is the standard's table.
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub enum State {
            $($state),*
        }

        impl State {
            /// Every state, in the order of their codes (`state as u8`).
            pub const ALL: &'static [State] = &[$(State::$state),*];

            pub fn name(self) -> &'static str {
                match self {
                    $(State::$state => $name),*
                }
            }
        }
    };
}

states! {
    Instantiated => "instantiated",
    InitializationMode => "initialization mode",
    StepComplete => "step complete",
    StepInProgress => "step in progress",
    StepFailed => "step failed",
    StepCanceled => "step canceled",
    Terminated => "terminated",
    Error => "error",
    Fatal => "fatal",
}

impl State {
    const fn bit(self) -> u16 {
        1 << (self as u16)
    }

    /// The state of code `c` (`state as u8`), if any.
    pub fn from_code(c: u8) -> Option<State> {
        State::ALL.iter().copied().find(|s| *s as u8 == c)
    }
}

/// The FMI functions that take a component (`fmi2GetTypesPlatform`/`fmi2GetVersion`/`fmi2Instantiate` do not).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Call {
    SetDebugLogging,
    FreeInstance,
    SetupExperiment,
    EnterInitializationMode,
    ExitInitializationMode,
    Terminate,
    Reset,
    Get,
    SetInstantiated,
    SetInitialization,
    SetContinuousTime,
    FmuState,
    GetDirectionalDerivative,
    SetRealInputDerivatives,
    GetRealOutputDerivatives,
    DoStep,
    CancelStep,
    GetStatus,
    /// A model-exchange function: exported for importers that bind every FMI 2.0 symbol, always refused.
    ModelExchange,
}

use State::*;

const fn mask(states: &[State]) -> u16 {
    let mut m = 0;
    let mut i = 0;
    while i < states.len() {
        m |= states[i].bit();
        i += 1;
    }
    m
}

const ALL_BUT_FATAL: u16 = mask(State::ALL) & !Fatal.bit();
/// Every state a live instance can be in (`StepInProgress` never is: steps run synchronously).
const LIVE: u16 = ALL_BUT_FATAL & !StepInProgress.bit();

impl Call {
    /// The states the standard allows this call in.
    fn allowed(self) -> u16 {
        match self {
            Call::SetDebugLogging => ALL_BUT_FATAL,
            Call::FreeInstance | Call::Reset | Call::FmuState | Call::ModelExchange => LIVE,
            Call::SetupExperiment | Call::EnterInitializationMode | Call::SetInstantiated => {
                mask(&[Instantiated])
            }
            Call::ExitInitializationMode | Call::SetInitialization => mask(&[InitializationMode]),
            Call::Terminate => mask(&[StepComplete, StepFailed, StepCanceled]),
            Call::Get | Call::GetDirectionalDerivative => mask(&[
                InitializationMode,
                StepComplete,
                StepFailed,
                StepCanceled,
                Terminated,
                Error,
            ]),
            Call::SetContinuousTime => mask(&[StepComplete]),
            Call::SetRealInputDerivatives => {
                mask(&[Instantiated, InitializationMode, StepComplete])
            }
            Call::GetRealOutputDerivatives => {
                mask(&[StepComplete, StepFailed, StepCanceled, Terminated, Error])
            }
            Call::DoStep => mask(&[StepComplete]),
            Call::CancelStep => mask(&[StepInProgress]),
            Call::GetStatus => mask(&[StepComplete, StepInProgress, StepFailed, Terminated]),
        }
    }

    pub fn is_allowed_in(self, state: State) -> bool {
        self.allowed() & state.bit() != 0
    }

    /// The `fmi2Set*` variant allowed in `state`, if any: inputs may be set in instantiated, initialisation
    /// and step-complete states (the model has no parameters or tunables).
    pub fn set_for(state: State) -> Call {
        match state {
            Instantiated => Call::SetInstantiated,
            InitializationMode => Call::SetInitialization,
            _ => Call::SetContinuousTime,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn do_step_only_after_initialisation() {
        assert!(!Call::DoStep.is_allowed_in(Instantiated));
        assert!(!Call::DoStep.is_allowed_in(InitializationMode));
        assert!(Call::DoStep.is_allowed_in(StepComplete));
        assert!(!Call::DoStep.is_allowed_in(StepFailed));
        assert!(!Call::DoStep.is_allowed_in(Terminated));
    }

    #[test]
    fn set_is_forbidden_after_terminate_and_in_error() {
        for s in [Terminated, Error, StepFailed, Fatal] {
            assert!(!Call::set_for(s).is_allowed_in(s), "{s:?}");
        }
        for s in [Instantiated, InitializationMode, StepComplete] {
            assert!(Call::set_for(s).is_allowed_in(s), "{s:?}");
        }
    }

    #[test]
    fn codes_round_trip() {
        for (i, s) in State::ALL.iter().enumerate() {
            assert_eq!(State::from_code(*s as u8), Some(*s));
            assert_eq!(*s as usize, i);
        }
        assert_eq!(State::from_code(State::ALL.len() as u8), None);
    }

    #[test]
    fn fatal_allows_nothing() {
        for c in [
            Call::FreeInstance,
            Call::Reset,
            Call::Get,
            Call::SetDebugLogging,
            Call::FmuState,
        ] {
            assert!(!c.is_allowed_in(Fatal));
        }
        assert!(Call::FreeInstance.is_allowed_in(Error));
        assert!(Call::Reset.is_allowed_in(Error));
    }
}
