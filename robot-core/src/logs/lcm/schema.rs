//! LCM type descriptions and the fingerprints computed from them (lcm-gen's hash).

/// The type of a struct member.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MemberType {
    /// A primitive, by its LCM name (`int64_t`, `float`, …).
    Primitive(&'static str),
    /// A nested struct.
    Struct(&'static LcmType),
}

/// A struct member: type, name, and array dimensions (each a number or the name of an
/// earlier length field).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Member {
    /// Its type.
    pub ty: MemberType,
    /// Its name.
    pub name: &'static str,
    /// Array dimensions, outermost first; empty for a scalar.
    pub dims: &'static [&'static str],
}

/// An LCM struct type, as much of its schema as the fingerprint depends on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LcmType {
    /// The struct's name (not part of the fingerprint).
    pub name: &'static str,
    /// Members in declaration order.
    pub members: &'static [Member],
}

impl LcmType {
    /// The fingerprint that starts every encoded message of this type (lcm-gen's rule).
    pub fn fingerprint(&self) -> u64 {
        self.hash_recursive(&mut Vec::new())
    }

    /// lcm-gen's base hash: member names, primitive type names and dimensions, but not the
    /// struct's name, so renaming a type keeps its messages readable.
    pub fn base_hash(&self) -> u64 {
        let mut v: i64 = 0x1234_5678;
        for m in self.members {
            v = hash_string(v, m.name);
            if let MemberType::Primitive(t) = m.ty {
                v = hash_string(v, t);
            }
            v = hash_update(v, m.dims.len() as u8);
            for dim in m.dims {
                let constant = dim.bytes().all(|b| b.is_ascii_digit());
                v = hash_update(v, if constant { 0 } else { 1 });
                v = hash_string(v, dim);
            }
        }
        v as u64
    }

    /// The base hash plus the nested structs' hashes, rotated left by one; a type already
    /// being hashed further up contributes 0 (lcm-gen's cycle rule).
    fn hash_recursive(&self, parents: &mut Vec<&'static str>) -> u64 {
        // By name: a const's copies need not share an address.
        if parents.contains(&self.name) {
            return 0;
        }
        parents.push(self.name);
        let mut hash = self.base_hash();
        for m in self.members {
            if let MemberType::Struct(t) = m.ty {
                hash = hash.wrapping_add(t.hash_recursive(parents));
            }
        }
        parents.pop();
        hash.rotate_left(1)
    }
}

fn hash_update(v: i64, c: u8) -> i64 {
    // lcm-gen adds a C `char`: signed.
    ((v << 8) ^ (v >> 55)).wrapping_add(i64::from(c as i8))
}

fn hash_string(v: i64, s: &str) -> i64 {
    s.bytes().fold(hash_update(v, s.len() as u8), hash_update)
}

/// Schemas of the course's message types (`tests/data/lcm/types-*`).
pub mod types {
    use super::{LcmType, Member, MemberType};

    const fn scalar(ty: &'static str, name: &'static str) -> Member {
        Member {
            ty: MemberType::Primitive(ty),
            name,
            dims: &[],
        }
    }

    const fn array(ty: &'static str, name: &'static str, dims: &'static [&'static str]) -> Member {
        Member {
            ty: MemberType::Primitive(ty),
            name,
            dims,
        }
    }

    /// `pose_xyt_t` (2015, 2018); also the 2018 `odometry_t` and `pose2D_t`, which have the
    /// same members and so the same fingerprint.
    pub const POSE_XYT_T: LcmType = LcmType {
        name: "pose_xyt_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("float", "x"),
            scalar("float", "y"),
            scalar("float", "theta"),
        ],
    };

    /// `lidar_t` (2018); also the 2015 `rplidar_laser_t` (same members).
    pub const LIDAR_T: LcmType = LcmType {
        name: "lidar_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("int32_t", "num_ranges"),
            array("float", "ranges", &["num_ranges"]),
            array("float", "thetas", &["num_ranges"]),
            array("int64_t", "times", &["num_ranges"]),
            array("float", "intensities", &["num_ranges"]),
        ],
    };

    /// `odometry_t` of 2015 (pose, wheel distances and speeds).
    pub const ODOMETRY_2015_T: LcmType = LcmType {
        name: "odometry_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("float", "x"),
            scalar("float", "y"),
            scalar("float", "theta"),
            scalar("float", "total_left_distance"),
            scalar("float", "total_right_distance"),
            scalar("float", "wheelbase"),
            scalar("float", "left_wheel_speed"),
            scalar("float", "right_wheel_speed"),
        ],
    };

    /// `mbot_encoder_t` as the 2018 logs hold it: the deltas are `int16_t`, not the
    /// `int64_t` of the bundled `.lcm` file (whose fingerprint no log matches).
    pub const MBOT_ENCODER_T: LcmType = LcmType {
        name: "mbot_encoder_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("int64_t", "leftticks"),
            scalar("int64_t", "rightticks"),
            scalar("int16_t", "left_delta"),
            scalar("int16_t", "right_delta"),
        ],
    };

    /// `mbot_encoder_t` as the bundled 2018 `.lcm` file declares it (not what was logged).
    pub const MBOT_ENCODER_T_SCHEMA_FILE: LcmType = LcmType {
        name: "mbot_encoder_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("int64_t", "leftticks"),
            scalar("int64_t", "rightticks"),
            scalar("int64_t", "left_delta"),
            scalar("int64_t", "right_delta"),
        ],
    };

    /// `maebot_encoders_t` (2015).
    pub const MAEBOT_ENCODERS_T: LcmType = LcmType {
        name: "maebot_encoders_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("int32_t", "left_ticks_total"),
            scalar("int32_t", "right_ticks_total"),
        ],
    };

    /// `occupancy_grid_t` (2018): the SLAM map.
    pub const OCCUPANCY_GRID_T: LcmType = LcmType {
        name: "occupancy_grid_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("float", "origin_x"),
            scalar("float", "origin_y"),
            scalar("float", "meters_per_cell"),
            scalar("int32_t", "width"),
            scalar("int32_t", "height"),
            scalar("int32_t", "num_cells"),
            array("int8_t", "cells", &["num_cells"]),
        ],
    };

    /// `mbot_imu_t` (2018); fingerprint only.
    pub const MBOT_IMU_T: LcmType = LcmType {
        name: "mbot_imu_t",
        members: &[
            scalar("int64_t", "utime"),
            array("float", "gyro", &["3"]),
            array("float", "accel", &["3"]),
            array("float", "mag", &["3"]),
            array("float", "tb_angles", &["3"]),
            scalar("float", "temp"),
        ],
    };

    /// `maebot_imu_t` (2015); fingerprint only.
    pub const MAEBOT_IMU_T: LcmType = LcmType {
        name: "maebot_imu_t",
        members: &[
            scalar("int64_t", "utime"),
            array("double", "raw_acceleration", &["3"]),
            array("double", "raw_angular_velocity", &["3"]),
            array("double", "raw_orientation", &["3"]),
        ],
    };

    /// `mbot_motor_command_t` (2018); fingerprint only.
    pub const MBOT_MOTOR_COMMAND_T: LcmType = LcmType {
        name: "mbot_motor_command_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("float", "trans_v"),
            scalar("float", "angular_v"),
        ],
    };

    /// `timestamp_t` (2018); fingerprint only.
    pub const TIMESTAMP_T: LcmType = LcmType {
        name: "timestamp_t",
        members: &[scalar("int64_t", "utime")],
    };

    /// `particle_t` (2018): nests `pose_xyt_t` twice; fingerprint only.
    pub const PARTICLE_T: LcmType = LcmType {
        name: "particle_t",
        members: &[
            Member {
                ty: MemberType::Struct(&POSE_XYT_T),
                name: "pose",
                dims: &[],
            },
            Member {
                ty: MemberType::Struct(&POSE_XYT_T),
                name: "parent_pose",
                dims: &[],
            },
            scalar("double", "weight"),
        ],
    };

    /// `particles_t` (2018): an array of `particle_t`; fingerprint only.
    pub const PARTICLES_T: LcmType = LcmType {
        name: "particles_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("int32_t", "num_particles"),
            Member {
                ty: MemberType::Struct(&PARTICLE_T),
                name: "particles",
                dims: &["num_particles"],
            },
        ],
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_match_the_ones_in_the_logs() {
        use types::*;
        let cases: [(&'static LcmType, u64); 11] = [
            (&POSE_XYT_T, 0x1f31_7af1_2462_76ac),
            (&LIDAR_T, 0x89dc_5b87_9a50_56cf),
            (&MBOT_ENCODER_T, 0xa8b0_4e85_ffa9_d1d1),
            (&MBOT_IMU_T, 0x5d3f_1ec7_4214_2382),
            (&PARTICLES_T, 0xe2a7_67ec_6d2a_b420),
            (&OCCUPANCY_GRID_T, 0xd544_7e49_4a66_cc92),
            (&MAEBOT_ENCODERS_T, 0x7d09_0bfb_221d_74f9),
            (&MAEBOT_IMU_T, 0xed96_6784_1462_37ec),
            (&MBOT_MOTOR_COMMAND_T, 0xe817_386d_f0c4_05a3),
            (&TIMESTAMP_T, 0x4d0d_41c1_f105_b12f),
            // Not in any bundled log: pinned so a change to the rule shows.
            (&ODOMETRY_2015_T, 0x5bfe_6712_e31e_e3a9),
        ];
        for (ty, expected) in cases {
            assert_eq!(ty.fingerprint(), expected, "{}", ty.name);
        }
        assert_ne!(
            MBOT_ENCODER_T_SCHEMA_FILE.fingerprint(),
            MBOT_ENCODER_T.fingerprint()
        );
    }
}
