//! What the virtual devices ask of the world: the ranges of a scan, the
//! turntable's and the base's true motion. The simulator implements these;
//! tests plug in fixed patterns.

/// The beam timing of one scan the virtual LMS291 is about to measure, in
/// the `ScanPacket` interlace model (`tilt3d_shared_types::ScanPacket::beam_stamp_ns`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanTiming {
    /// Time of beam 0 of the first revolution (CLOCK_MONOTONIC, or simulated time offline).
    pub first_beam_stamp_ns: u64,
    /// Time of the last beam measured.
    pub last_beam_stamp_ns: u64,
    /// Angle of beam 0, degrees (−90 for 180°, −50 for 100°).
    pub start_angle_deg: f64,
    /// Angular step, degrees.
    pub resolution_deg: f64,
    pub field_of_view_deg: u16,
    pub interlace: u8,
    pub value_count: usize,
}

impl ScanTiming {
    /// A `ScanPacket` carrying only the timing fields, whose
    /// `beam_stamp_ns(j)` gives each beam's own time.
    pub fn as_packet(&self) -> tilt3d_shared_types::ScanPacket {
        let mut p = tilt3d_shared_types::ScanPacket::zeroed();
        p.first_beam_stamp_ns = self.first_beam_stamp_ns;
        p.last_beam_stamp_ns = self.last_beam_stamp_ns;
        p.start_angle_cdeg = (self.start_angle_deg * 100.0).round() as i16;
        p.resolution_cdeg = (self.resolution_deg * 100.0).round() as u16;
        p.field_of_view_deg = self.field_of_view_deg;
        p.interlace = self.interlace;
        p.value_count = self.value_count as u16;
        p
    }
}

/// Where the virtual LMS291 takes its measurements from.
pub trait RangeSource: Send {
    /// Measures one scan: writes `out[j]` for every beam `j` of `timing`,
    /// in **millimetres** (the device converts to its configured unit), as a
    /// true range with the sensor's noise already applied, or one of the
    /// [`Echo`] outcomes. Each beam is measured at its own time.
    fn measure(&mut self, timing: &ScanTiming, out: &mut [Echo]);
}

/// One beam's outcome, before the device encodes it in the telegram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Echo {
    /// A measured range, millimetres.
    Range(f64),
    /// Nothing within range (code 0x1FF7 ">max").
    OutOfRange,
    /// Echo too weak (code 0x1FFB "SNR too small").
    LowSignal,
    /// Blinded receiver (code 0x1FFE).
    Dazzle,
}

/// The turntable's true angles as the simulator knows them (after backlash),
/// for ray casting each beam at its own time.
pub trait TurntableTruth: Send + Sync {
    /// (pan_deg, pitch_deg) at `stamp_ns`.
    fn angles_deg_at(&self, stamp_ns: u64) -> (f64, f64);
}

/// The robot's true motion as the simulator knows it, for the virtual base's sensors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseTruthSample {
    /// Distance travelled along the path since start, metres (what ideal wheel odometry integrates).
    pub distance_m: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub heading_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub speed_mps: f64,
    pub yaw_rate_dps: f64,
}

pub trait BaseTruth: Send + Sync {
    fn sample_at(&self, stamp_ns: u64) -> BaseTruthSample;
}
