//! The servo-driver process's logic: Dynamixel MX-64 servos on one RS-485 bus as a backend of the
//! servo contract ([`driver::Driver`] implements `pipesnake_servo::ServoBackend`), over any
//! `pipesnake_dynamixel::bus::Port`: a real serial port, the emulator on a pty, or in memory.

#![warn(missing_docs)]

pub mod driver;

use iceoryx2::service::Service;
use pipesnake_dynamixel::bus::Bus;
use pipesnake_dynamixel::table::Protocol;
use pipesnake_runtime::{Context, Error, Process, Vitals};
use pipesnake_servo::serve::{Pacing, ServoLoop};
use pipesnake_servo::ServoLimits;
use pipesnake_types::codes::ProcessKind;
use std::time::Duration;

/// The servo-driver process: the servo loop around the Dynamixel driver on `[driver].port`.
pub struct ServoDriver<S: Service> {
    servo: ServoLoop<driver::Driver<Box<dyn serialport::SerialPort>>, S>,
    port: String,
}

impl<S: Service> Process<S> for ServoDriver<S> {
    const KIND: ProcessKind = ProcessKind::ServoDriver;
    type Args = pipesnake_runtime::process::NoArgs;

    fn new(ctx: &Context<S>, _: Self::Args) -> Result<Self, Error> {
        let c = &ctx.config;
        let d = &c.driver;
        let servos = c
            .servo_map()
            .map_err(|e| Error::config(e.in_file(&ctx.config_path)))?;
        let port = serialport::new(d.port.to_string_lossy(), d.baud)
            .timeout(Duration::from_millis(5))
            .open()
            .map_err(|e| Error::failed(format!("opening {}: {e}", d.port.display())))?;
        let protocol = if d.protocol == 1 {
            Protocol::V1
        } else {
            Protocol::V2
        };
        let mut bus = Bus::new(port, protocol, d.baud);
        bus.spin = d.spin_wait;
        let stale = Duration::from_secs_f64(d.stale_after_s / c.time_scale);
        let mut driver = driver::Driver::new(bus, &servos, c.robot.units(), stale);
        driver.set_yaw_i_gain(d.yaw_i_gain, d.yaw_i_gain_joints);
        let limits =
            ServoLimits::for_robot(&c.robot, c.servo.joint_speed_limit_rad_s).with_servos(&servos);
        let pacing = Pacing::OnTargets { spin: d.spin_wait };
        Ok(ServoDriver {
            servo: ServoLoop::new(ctx, driver, limits, pacing)?,
            port: d.port.display().to_string(),
        })
    }

    fn ready(&self) -> String {
        format!("driving the bus on {}", self.port)
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        self.servo.step()
    }

    fn vitals(&self) -> Vitals {
        self.servo.vitals()
    }

    fn stop(&mut self, _: &Context<S>) -> Result<(), Error> {
        tracing::info!(stats = ?self.servo.backend().stats(), "bus counters");
        self.servo.stop()
    }
}
