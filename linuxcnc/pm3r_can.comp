component pm3r_can "LinuxCNC to the three pm3r drives over SocketCAN (CAN FD): setpoints each servo period, statuses back, the platform orientation as joint feedback";

description """
Streams the pm3r drives' setpoint (full or compact profile) every servo period from three
joints (A, B, C as phi_x, phi_y, phi_z, in degrees), reads their Status/Servo (or Compact)
frames without blocking, and gives back the orientation from the three measured motor angles by
the firmware core's forward kinematics. docs/linuxcnc.md has the pins, the parameters, the
setpoint's derivatives and what a fault does.
""";

pin in float pos_cmd#[3] "joint N's position command (degrees): joint.N.motor-pos-cmd";
pin out float pos_fb#[3] "joint N's position feedback (degrees): the forward kinematics of the measured motor angles";
pin in bit amp_enable#[3] "joint N's amp-enable-out: all three on enables the drives, any off disables all three";
pin out bit amp_fault#[3] "to joint N's amp-fault-in: drive N faulted, silent, not enabled, or the feedback failed";
pin in bit estop = false "true: DISABLE all three drives at once, whatever amp-enable says";
pin in bit ff = true "the drives' torque and friction feedforward (SET_FF on a change; closed loop)";
pin out s32 state#[3] "drive N's state: 0 BOOT, 1 IDLE, 2 ENABLED, 3 FAULT";
pin out s32 fault#[3] "drive N's fault: 0 NONE, 1 CORE, 2 WATCHDOG, 3 ENCODER, 4 FOLLOWING_ERROR, 5 PEER";
pin out s32 why#[3] "why amp-fault N is raised: 0 no, 1 drive fault, 2 silent, 3 not enabled, 4 feedback, 5 send failed";
pin out float ferror#[3] "drive N's following error (rad at the motor; 0 in open loop)";
pin out float tau_ff#[3] "drive N's feedforward torque (N*m at the motor shaft)";
pin out float theta#[3] "drive N's measured motor angle (rad; open loop: the command)";
pin out s32 fk_status "the last forward kinematics' pm3r_fk_status (0 ok)";
pin out u32 setpoints "setpoints sent since the last enable";
pin out u32 rx_frames "frames received";
pin out u32 tx_errors "frames the socket did not take";

option singleton yes;
option extra_setup yes;
option extra_cleanup yes;

function _ "one servo period: read the bus, send, feedback";
license "GPL"; // HAL components are GPL, as LinuxCNC
author "pm3r";
;;

#include "pm3r_hal.h"

static char *iface = "can0";
RTAPI_MP_STRING(iface, "the drives' CAN FD interface");
static char *machine = "";
RTAPI_MP_STRING(machine, "the machine file (JSON), the drives' --params");
static char *profile = "full";
RTAPI_MP_STRING(profile, "full (Setpoint, Status/Servo) or compact (SetpointCompact, Compact)");
static int period_us = 1000;
RTAPI_MP_INT(period_us, "the servo period (us): [EMCMOT]SERVO_PERIOD / 1000");
static int lead_ms = 4;
RTAPI_MP_INT(lead_ms, "the drives' lead (ms), from the servo period (pm3r_hil.run.realtime)");
static int watchdog_ms = 5;
RTAPI_MP_INT(watchdog_ms, "the drives' watchdog (ms), from the servo period (pm3r_hil.run.realtime)");

static pm3r_hal_out hal_out;
static int told;

EXTRA_SETUP()
{
    char err[512];
    (void)prefix;
    (void)extra_arg;
    if (pm3r_hal_setup(iface, machine, profile, period_us, lead_ms, watchdog_ms, err,
                       sizeof err) != 0) {
        /* the one line a machine builder sees; halcmd then says the load failed */
        rtapi_print_msg(RTAPI_MSG_ERR, "pm3r_can: %s\n", err);
        return -EINVAL;
    }
    rtapi_print_msg(RTAPI_MSG_INFO,
                    "pm3r_can: %s, machine %s, profile %s, period %d us, lead %d ms, watchdog %d ms\n",
                    iface, machine, profile, period_us, lead_ms, watchdog_ms);
    return 0;
}

EXTRA_CLEANUP()
{
    pm3r_hal_cleanup();
}

FUNCTION(_)
{
    char err[200];
    const double cmd[3] = {pos_cmd(0), pos_cmd(1), pos_cmd(2)};
    const int en[3] = {amp_enable(0), amp_enable(1), amp_enable(2)};
    if (pm3r_hal_period(period, cmd, en, estop, ff, &hal_out, err, sizeof err) != 0) {
        if (!told) {
            rtapi_print_msg(RTAPI_MSG_ERR, "pm3r_can: %s\n", err);
            told = 1;
        }
    }
    for (int i = 0; i < 3; ++i) {
        pos_fb(i) = hal_out.o_pos_fb[i];
        amp_fault(i) = hal_out.o_amp_fault[i];
        state(i) = hal_out.o_state[i];
        fault(i) = hal_out.o_fault[i];
        why(i) = hal_out.o_why[i];
        ferror(i) = hal_out.o_ferror[i];
        tau_ff(i) = hal_out.o_tau_ff[i];
        theta(i) = hal_out.o_theta[i];
    }
    fk_status = hal_out.o_fk_status;
    setpoints = hal_out.o_setpoints;
    rx_frames = hal_out.o_rx;
    tx_errors = hal_out.o_tx_errors;
}
