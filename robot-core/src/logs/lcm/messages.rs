//! Decoding the course's LCM message types, fingerprint first.

use super::{types, LcmError, LcmType};

/// A message type this module decodes.
pub trait LcmMessage: Sized {
    /// Its schema.
    const TYPE: &'static LcmType;

    /// Decodes one message's data, checking the fingerprint and that nothing is left over.
    fn decode(data: &[u8]) -> Result<Self, LcmError>;
}

/// Bounds-checked big-endian reading of one message.
struct Decoder<'a> {
    data: &'a [u8],
    pos: usize,
    ty: &'static LcmType,
}

impl<'a> Decoder<'a> {
    fn new(data: &'a [u8], ty: &'static LcmType) -> Result<Self, LcmError> {
        let mut d = Decoder { data, pos: 0, ty };
        let found = u64::from_be_bytes(d.take()?);
        let expected = ty.fingerprint();
        if found != expected {
            return Err(LcmError::Fingerprint {
                type_name: ty.name,
                expected,
                found,
            });
        }
        Ok(d)
    }

    fn truncated(&self, needed: usize) -> LcmError {
        LcmError::TruncatedMessage {
            type_name: self.ty.name,
            needed,
            available: self.data.len(),
        }
    }

    fn bytes(&mut self, n: usize) -> Result<&'a [u8], LcmError> {
        let end = self.pos.checked_add(n).ok_or(self.truncated(usize::MAX))?;
        let b = self.data.get(self.pos..end).ok_or(self.truncated(end))?;
        self.pos = end;
        Ok(b)
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], LcmError> {
        let b = self.bytes(N)?;
        b.try_into().map_err(|_| self.truncated(self.pos))
    }

    fn i8(&mut self) -> Result<i8, LcmError> {
        Ok(i8::from_be_bytes(self.take()?))
    }
    fn i16(&mut self) -> Result<i16, LcmError> {
        Ok(i16::from_be_bytes(self.take()?))
    }
    fn i32(&mut self) -> Result<i32, LcmError> {
        Ok(i32::from_be_bytes(self.take()?))
    }
    fn i64(&mut self) -> Result<i64, LcmError> {
        Ok(i64::from_be_bytes(self.take()?))
    }
    fn f32(&mut self) -> Result<f32, LcmError> {
        Ok(f32::from_be_bytes(self.take()?))
    }

    /// A length field as a count.
    fn length(&mut self, field: &'static str) -> Result<usize, LcmError> {
        let value = self.i32()?;
        usize::try_from(value).map_err(|_| LcmError::NegativeLength {
            type_name: self.ty.name,
            field,
            value: i64::from(value),
        })
    }

    /// `n` elements of `size` bytes each; checks the length before allocating, so a corrupt
    /// count cannot ask for gigabytes.
    fn array<T>(
        &mut self,
        n: usize,
        size: usize,
        mut element: impl FnMut(&mut Self) -> Result<T, LcmError>,
    ) -> Result<Vec<T>, LcmError> {
        let needed = n
            .checked_mul(size)
            .and_then(|b| b.checked_add(self.pos))
            .ok_or(self.truncated(usize::MAX))?;
        if needed > self.data.len() {
            return Err(self.truncated(needed));
        }
        (0..n).map(|_| element(self)).collect()
    }

    fn finish(self) -> Result<(), LcmError> {
        let extra = self.data.len().saturating_sub(self.pos);
        if extra > 0 {
            return Err(LcmError::TrailingBytes {
                type_name: self.ty.name,
                extra,
            });
        }
        Ok(())
    }
}

/// `lidar_t` / `rplidar_laser_t`: one lidar rotation, parallel arrays per beam.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarMsg {
    /// Message time, µs.
    pub utime: i64,
    /// Ranges, metres.
    pub ranges: Vec<f32>,
    /// Beam angles, radians, in the sensor's own sense of rotation.
    pub thetas: Vec<f32>,
    /// Beam times, µs.
    pub times: Vec<i64>,
    /// Intensities, unitless.
    pub intensities: Vec<f32>,
}

impl LcmMessage for LidarMsg {
    const TYPE: &'static LcmType = &types::LIDAR_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let utime = d.i64()?;
        let n = d.length("num_ranges")?;
        let msg = LidarMsg {
            utime,
            ranges: d.array(n, 4, Decoder::f32)?,
            thetas: d.array(n, 4, Decoder::f32)?,
            times: d.array(n, 8, Decoder::i64)?,
            intensities: d.array(n, 4, Decoder::f32)?,
        };
        d.finish()?;
        Ok(msg)
    }
}

/// `pose_xyt_t`, the 2018 `odometry_t` and `pose2D_t`: a stamped planar pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseXytMsg {
    /// µs.
    pub utime: i64,
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Radians.
    pub theta: f32,
}

impl LcmMessage for PoseXytMsg {
    const TYPE: &'static LcmType = &types::POSE_XYT_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let msg = PoseXytMsg {
            utime: d.i64()?,
            x: d.f32()?,
            y: d.f32()?,
            theta: d.f32()?,
        };
        d.finish()?;
        Ok(msg)
    }
}

/// The 2015 `odometry_t`: pose plus wheel odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry2015Msg {
    /// µs.
    pub utime: i64,
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Radians.
    pub theta: f32,
    /// Metres.
    pub total_left_distance: f32,
    /// Metres.
    pub total_right_distance: f32,
    /// Metres.
    pub wheelbase: f32,
    /// m/s.
    pub left_wheel_speed: f32,
    /// m/s.
    pub right_wheel_speed: f32,
}

impl LcmMessage for Odometry2015Msg {
    const TYPE: &'static LcmType = &types::ODOMETRY_2015_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let msg = Odometry2015Msg {
            utime: d.i64()?,
            x: d.f32()?,
            y: d.f32()?,
            theta: d.f32()?,
            total_left_distance: d.f32()?,
            total_right_distance: d.f32()?,
            wheelbase: d.f32()?,
            left_wheel_speed: d.f32()?,
            right_wheel_speed: d.f32()?,
        };
        d.finish()?;
        Ok(msg)
    }
}

/// `mbot_encoder_t` (2018, as logged): tick totals and the last period's deltas.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MbotEncoderMsg {
    /// µs.
    pub utime: i64,
    /// Left wheel ticks since start.
    pub left_ticks: i64,
    /// Right wheel ticks since start.
    pub right_ticks: i64,
    /// Left ticks in the last period.
    pub left_delta: i16,
    /// Right ticks in the last period.
    pub right_delta: i16,
}

impl LcmMessage for MbotEncoderMsg {
    const TYPE: &'static LcmType = &types::MBOT_ENCODER_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let msg = MbotEncoderMsg {
            utime: d.i64()?,
            left_ticks: d.i64()?,
            right_ticks: d.i64()?,
            left_delta: d.i16()?,
            right_delta: d.i16()?,
        };
        d.finish()?;
        Ok(msg)
    }
}

/// `maebot_encoders_t` (2015): tick totals.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MaebotEncodersMsg {
    /// µs.
    pub utime: i64,
    /// Left wheel ticks since start.
    pub left_ticks_total: i32,
    /// Right wheel ticks since start.
    pub right_ticks_total: i32,
}

impl LcmMessage for MaebotEncodersMsg {
    const TYPE: &'static LcmType = &types::MAEBOT_ENCODERS_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let msg = MaebotEncodersMsg {
            utime: d.i64()?,
            left_ticks_total: d.i32()?,
            right_ticks_total: d.i32()?,
        };
        d.finish()?;
        Ok(msg)
    }
}

/// `occupancy_grid_t` (2018): the SLAM map, row-major from the lowest y, i8 log-odds.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGridMsg {
    /// µs.
    pub utime: i64,
    /// Map x of the grid's corner, metres.
    pub origin_x: f32,
    /// Map y of the grid's corner, metres.
    pub origin_y: f32,
    /// Cell size, metres.
    pub meters_per_cell: f32,
    /// Columns.
    pub width: i32,
    /// Rows.
    pub height: i32,
    /// Log-odds, row-major.
    pub cells: Vec<i8>,
}

impl OccupancyGridMsg {
    /// The map as a grid (checks size and cell count).
    pub fn to_grid(&self) -> Result<crate::grid::OccupancyGrid, crate::grid::GridError> {
        let bad_size = crate::grid::GridError::BadSize {
            width: self.width.max(0) as u64,
            height: self.height.max(0) as u64,
        };
        let width = usize::try_from(self.width).map_err(|_| bad_size.clone())?;
        let height = usize::try_from(self.height).map_err(|_| bad_size)?;
        crate::grid::OccupancyGrid::from_cells(
            width,
            height,
            f64::from(self.meters_per_cell),
            crate::geometry::Point2::new(f64::from(self.origin_x), f64::from(self.origin_y)),
            self.cells.clone(),
        )
    }
}

impl LcmMessage for OccupancyGridMsg {
    const TYPE: &'static LcmType = &types::OCCUPANCY_GRID_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let utime = d.i64()?;
        let origin_x = d.f32()?;
        let origin_y = d.f32()?;
        let meters_per_cell = d.f32()?;
        let width = d.i32()?;
        let height = d.i32()?;
        let n = d.length("num_cells")?;
        let cells = d.array(n, 1, Decoder::i8)?;
        d.finish()?;
        Ok(OccupancyGridMsg {
            utime,
            origin_x,
            origin_y,
            meters_per_cell,
            width,
            height,
            cells,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn pose_data(utime: i64, x: f32, y: f32, theta: f32) -> Vec<u8> {
        let mut b = types::POSE_XYT_T.fingerprint().to_be_bytes().to_vec();
        b.extend_from_slice(&utime.to_be_bytes());
        for v in [x, y, theta] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        b
    }

    pub(crate) fn lidar_data(utime: i64, beams: &[(f32, f32, i64)]) -> Vec<u8> {
        let mut b = types::LIDAR_T.fingerprint().to_be_bytes().to_vec();
        b.extend_from_slice(&utime.to_be_bytes());
        b.extend_from_slice(&(beams.len() as i32).to_be_bytes());
        beams
            .iter()
            .for_each(|x| b.extend_from_slice(&x.0.to_be_bytes()));
        beams
            .iter()
            .for_each(|x| b.extend_from_slice(&x.1.to_be_bytes()));
        beams
            .iter()
            .for_each(|x| b.extend_from_slice(&x.2.to_be_bytes()));
        beams
            .iter()
            .for_each(|_| b.extend_from_slice(&1.0f32.to_be_bytes()));
        b
    }

    #[test]
    fn decodes_a_pose_and_a_lidar_message() {
        let pose = PoseXytMsg::decode(&pose_data(7, 1.0, -2.0, 0.5)).expect("pose");
        assert_eq!(
            (pose.utime, pose.x, pose.y, pose.theta),
            (7, 1.0, -2.0, 0.5)
        );
        let lidar =
            LidarMsg::decode(&lidar_data(5, &[(1.5, 0.1, 6), (2.5, 0.2, 7)])).expect("lidar");
        assert_eq!(lidar.utime, 5);
        assert_eq!(lidar.ranges, [1.5, 2.5]);
        assert_eq!(lidar.thetas, [0.1, 0.2]);
        assert_eq!(lidar.times, [6, 7]);
        assert_eq!(lidar.intensities, [1.0, 1.0]);
    }

    #[test]
    fn wrong_fingerprint_names_both() {
        let data = pose_data(7, 1.0, -2.0, 0.5);
        let err = LidarMsg::decode(&data).expect_err("not a lidar message");
        assert_eq!(
            err,
            LcmError::Fingerprint {
                type_name: "lidar_t",
                expected: types::LIDAR_T.fingerprint(),
                found: types::POSE_XYT_T.fingerprint(),
            }
        );
        assert!(err.to_string().contains("0x89dc5b879a5056cf"), "{err}");
    }

    #[test]
    fn truncated_or_padded_data_is_an_error_not_a_panic() {
        let data = lidar_data(5, &[(1.5, 0.1, 6), (2.5, 0.2, 7)]);
        for cut in 0..data.len() {
            let err = LidarMsg::decode(&data[..cut]).expect_err("truncated");
            assert!(
                matches!(err, LcmError::TruncatedMessage { .. }),
                "{cut}: {err}"
            );
        }
        let mut long = data.clone();
        long.push(0);
        assert_eq!(
            LidarMsg::decode(&long),
            Err(LcmError::TrailingBytes {
                type_name: "lidar_t",
                extra: 1
            })
        );
        // A huge or negative count fails before allocating.
        let mut huge = data.clone();
        huge[16..20].copy_from_slice(&i32::MAX.to_be_bytes());
        assert!(matches!(
            LidarMsg::decode(&huge),
            Err(LcmError::TruncatedMessage { .. })
        ));
        huge[16..20].copy_from_slice(&(-3i32).to_be_bytes());
        assert!(matches!(
            LidarMsg::decode(&huge),
            Err(LcmError::NegativeLength { value: -3, .. })
        ));
    }

    #[test]
    fn decodes_the_other_types() {
        let mut b = types::ODOMETRY_2015_T.fingerprint().to_be_bytes().to_vec();
        b.extend_from_slice(&3i64.to_be_bytes());
        for v in 1..=8 {
            b.extend_from_slice(&(v as f32).to_be_bytes());
        }
        let odo = Odometry2015Msg::decode(&b).expect("odometry");
        assert_eq!((odo.utime, odo.x, odo.right_wheel_speed), (3, 1.0, 8.0));
        assert_eq!(odo.wheelbase, 6.0);

        let mut b = types::MBOT_ENCODER_T.fingerprint().to_be_bytes().to_vec();
        for v in [4i64, 100, -200] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        b.extend_from_slice(&(-3i16).to_be_bytes());
        b.extend_from_slice(&5i16.to_be_bytes());
        let enc = MbotEncoderMsg::decode(&b).expect("encoder");
        assert_eq!(
            enc,
            MbotEncoderMsg {
                utime: 4,
                left_ticks: 100,
                right_ticks: -200,
                left_delta: -3,
                right_delta: 5
            }
        );

        let mut b = types::MAEBOT_ENCODERS_T
            .fingerprint()
            .to_be_bytes()
            .to_vec();
        b.extend_from_slice(&9i64.to_be_bytes());
        b.extend_from_slice(&(-1i32).to_be_bytes());
        b.extend_from_slice(&2i32.to_be_bytes());
        let enc = MaebotEncodersMsg::decode(&b).expect("maebot encoders");
        assert_eq!((enc.left_ticks_total, enc.right_ticks_total), (-1, 2));

        let mut b = types::OCCUPANCY_GRID_T.fingerprint().to_be_bytes().to_vec();
        b.extend_from_slice(&1i64.to_be_bytes());
        for v in [-1.0f32, -2.0, 0.5] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        for v in [3i32, 2, 6] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        b.extend_from_slice(&[0, 1, 2, 0x80, 0x7f, 0xff]);
        let map = OccupancyGridMsg::decode(&b).expect("map");
        assert_eq!(map.cells, [0, 1, 2, -128, 127, -1]);
        let grid = map.to_grid().expect("grid");
        assert_eq!((grid.width(), grid.height()), (3, 2));
        let bad = OccupancyGridMsg { width: 4, ..map };
        assert!(bad.to_grid().is_err());
    }
}
