//! The control loop: a law meets a plant at the control rate.
