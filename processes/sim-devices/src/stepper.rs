//! Virtual stepper motion controller of the turntable.
