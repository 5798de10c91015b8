//! The scans of a log through the mapper, as the robot's mapper takes them
//! (one scan of DAF delay), with the states that bracket each.

use tilt3d_mapper::frames::RigidTransform;
use tilt3d_mapper::{Mapper, ScanReport};
use tilt3d_shared_types::{PoseStamped, ScanPacket, TurntableState};

use crate::error::ReplayError;
use crate::outputs::Recorder;

/// How far a replay got (for progress bars).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    pub scans_done: usize,
    pub scans_total: usize,
}

/// One scan as the replay feeds it: the states bracketing it, the packet,
/// and the scanner → world transform those states give (Eq. 2 ∘ Eq. 6; the
/// states are constant over a replayed scan).
#[derive(Debug, Clone)]
pub(crate) struct Step {
    pub turntable: [TurntableState; 2],
    pub pose: [PoseStamped; 2],
    pub scan: ScanPacket,
    pub scanner_to_world: RigidTransform,
}

/// Runs `steps` through `mapper`; `after` sees each report (one scan late)
/// with its step before the recorder does, and may update the map.
pub(crate) fn drive(
    mapper: &mut Mapper,
    steps: &[Step],
    origin: &str,
    seq_to_index: impl Fn(u64) -> usize,
    recorder: &mut Recorder,
    mut after: impl FnMut(&mut Mapper, &ScanReport, &Step),
    progress: &mut dyn FnMut(Progress),
) -> Result<(), ReplayError> {
    let total = steps.len();
    let mut handle = |mapper: &mut Mapper, report: ScanReport| -> Result<(), ReplayError> {
        let step = steps.get(seq_to_index(report.seq)).ok_or_else(|| ReplayError::Input {
            origin: origin.to_string(),
            message: format!("the mapper reported scan seq {} that was never fed", report.seq),
        })?;
        after(mapper, &report, step);
        recorder.record(&report)
    };
    for (k, step) in steps.iter().enumerate() {
        let push_err = |what: &str, e: tilt3d_mapper::PushError| ReplayError::Input {
            origin: origin.to_string(),
            message: format!("scan {k}: {what} sample refused: {e}"),
        };
        for t in &step.turntable {
            mapper.push_turntable(t).map_err(|e| push_err("turntable", e))?;
        }
        for p in &step.pose {
            mapper.push_pose(p).map_err(|e| push_err("pose", e))?;
        }
        if let Some(r) = mapper.process_scan(&step.scan) {
            let r = r.clone();
            handle(mapper, r)?;
        }
        progress(Progress { scans_done: k + 1, scans_total: total });
    }
    if let Some(r) = mapper.flush() {
        let r = r.clone();
        handle(mapper, r)?;
    }
    Ok(())
}
