//! Virtual SICK LMS291 (issue 3).
