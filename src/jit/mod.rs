//! Cranelift: compiles gp expressions to native `extern "C" fn(*const f64, *mut f64)` laws.
