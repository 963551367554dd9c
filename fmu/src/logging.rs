//! Messages to the importer's `fmi2CallbackLogger`, through the callbacks copied at instantiation.

use crate::fmi2_types::{Fmi2CallbackFunctions, Fmi2Status};
use std::ffi::CString;

/// Log categories declared in `modelDescription.xml` (same order and names).
pub const CATEGORIES: [&str; 3] = ["logStatusError", "logStatusWarning", "logCalls"];
const CALLS: usize = 2;

/// The importer's logger and environment, owned by one instance.
pub struct Logger {
    callbacks: Option<Fmi2CallbackFunctions>,
    instance_name: CString,
    /// Debug logging switched on (`loggingOn` / `fmi2SetDebugLogging`).
    debug: bool,
    /// Which of `CATEGORIES` are enabled for debug messages.
    enabled: [bool; CATEGORIES.len()],
}

fn c_string(s: &str) -> CString {
    // An interior NUL would truncate the message; show it instead.
    CString::new(s.replace('\0', "\\0")).unwrap_or_default()
}

impl Logger {
    pub fn new(
        callbacks: Option<Fmi2CallbackFunctions>,
        instance_name: &str,
        debug: bool,
    ) -> Logger {
        Logger {
            callbacks,
            instance_name: c_string(instance_name),
            debug,
            enabled: [true; CATEGORIES.len()],
        }
    }

    pub fn instance_name(&self) -> &str {
        self.instance_name.to_str().unwrap_or("?")
    }

    /// `fmi2SetDebugLogging`: an empty list switches every category.
    pub fn set_debug(&mut self, on: bool, categories: &[String]) -> Result<(), String> {
        let mut idx = Vec::with_capacity(categories.len());
        for c in categories {
            match CATEGORIES.iter().position(|k| k == c) {
                Some(i) => idx.push(i),
                None => {
                    return Err(format!(
                        "unknown log category {c:?}; known: {}",
                        CATEGORIES.join(", ")
                    ))
                }
            }
        }
        if idx.is_empty() {
            self.debug = on;
            self.enabled = [on; CATEGORIES.len()];
        } else {
            for i in idx {
                self.enabled[i] = on;
            }
            self.debug = self.enabled.iter().any(|&e| e);
        }
        Ok(())
    }

    /// Errors and warnings are always reported; they are what the importer needs to see.
    pub fn status(&self, status: Fmi2Status, message: &str) {
        let category = if status >= Fmi2Status::Error {
            CATEGORIES[0]
        } else {
            CATEGORIES[1]
        };
        self.emit(status, category, message);
    }

    pub fn error(&self, message: &str) {
        self.status(Fmi2Status::Error, message);
    }

    /// A debug trace of one call, only when debug logging is on.
    pub fn call(&self, message: &str) {
        if self.debug && self.enabled[CALLS] {
            self.emit(Fmi2Status::Ok, CATEGORIES[CALLS], message);
        }
    }

    fn emit(&self, status: Fmi2Status, category: &str, message: &str) {
        let Some(cb) = self.callbacks else { return };
        let Some(logger) = cb.logger else { return };
        let cat = c_string(category);
        let msg = c_string(message);
        // The message goes through "%s" so a '%' in it is never read as a format directive.
        unsafe {
            logger(
                cb.component_environment,
                self.instance_name.as_ptr(),
                status,
                cat.as_ptr(),
                c"%s".as_ptr(),
                msg.as_ptr(),
            )
        };
    }
}

/// Log where no instance exists yet (a failing `fmi2Instantiate`): the callbacks may be absent.
pub fn log_without_instance(
    callbacks: Option<&Fmi2CallbackFunctions>,
    instance_name: &str,
    message: &str,
) {
    let logger = Logger::new(callbacks.copied(), instance_name, false);
    logger.error(message);
}
