//! Readers of robot logs: LCM event logs of the course's robots and CARMEN logs of the SLAM
//! benchmark.
