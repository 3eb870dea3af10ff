/* test_drive_closed.c: the drive in closed-loop mode on the fake port, whose plant is a rigid
 * axis (J theta'' = tau + load, J the axis' reflected inertia, the load standing in for
 * gravity at home). Each control cycle reads one count and writes one torque; a Servo frame
 * follows each Status with its seq and time, and its fields are the cycle's (checked against
 * the fake's record of counts and torques); SET_FF is accepted in every state and switches
 * without a bump; a silent encoder faults ENCODER, a run-away FOLLOWING_ERROR, and in FAULT the
 * hold brings the axis back to the angle of the fault while lockstep setpoints still advance
 * the cycles. Open loop never touches the encoder or the torque. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_wire.h"
#include "test_main.h"
#include "vectors.h"

#define TWO_PI 6.283185307179586

static pm3r_drive drive, open_drive;
static fake_port port, open_port;

static const double kZero[3] = {0.0, 0.0, 0.0};

/* A moment about x on the platform, N*m: a load on the axes that the torque FF carries (a
 * force through the fixed point would load none). */
static double moment_x = 0.0;

/* The drives' encoder_hold_cycles (closed_drive's configuration). */
static uint16_t hold_cycles = 0u;

static void send_wrench(pm3r_drive *d, fake_port *f)
{
    const double moment[3] = {moment_x, 0.0, 0.0};
    pm3r_can_frame fr;
    assert_int_equal(fake_wrench(&fr, kZero, kZero, moment), 0);
    fake_send_frame(d, f, &fr);
}

/* The home pose's motor angle and torque of axis 1, from an open-loop drive. */
static void home(pm3r_drive_variant variant, double *theta, double *tau)
{
    assert_int_equal(fake_drive_init(&open_drive, &open_port, 1u, variant, PM3R_DRIVE_LOCKSTEP), 0);
    send_wrench(&open_drive, &open_port);
    fake_send_command(&open_drive, &open_port, PM3R_DRIVE_CMD_ENABLE, 1u);
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, 0u, 0u, kZero, kZero, kZero, kZero), 0);
    fake_send_frame(&open_drive, &open_port, &f);
    /* The float drive's setpoints as floats; the q31 drive fills only the fixed-point ones
     * (2^-20 rad, 2^-27 N*m: pm3r_servo_cmd). */
    if (variant == PM3R_DRIVE_F32) {
        *theta = (double)open_drive.servo.theta;
        *tau = (double)open_drive.servo.tau;
    } else {
        *theta = ldexp((double)open_drive.servo.theta_raw, -PM3R_WIRE_FB_THETA);
        *tau = ldexp((double)open_drive.servo.tau_raw, -PM3R_WIRE_FB_TAU);
    }
    assert_true(*theta > 1.0 && fabs(*tau) > 1e-3); /* the premise: a real pose, a gravity load */
}

/* A closed-loop drive (node 1) on the fake port's rigid axis, at rest at home with the
 * gravity load there. Returns the home angle. */
static double closed_drive(pm3r_drive_variant variant, pm3r_drive_timing timing)
{
    double theta0, tau0;
    home(variant, &theta0, &tau0);
    pm3r_port p;
    pm3r_drive_config c;
    fake_port_alone(&port, &p, &c);
    c.variant = variant;
    c.timing = timing;
    c.closed_loop = 1u;
    c.encoder_hold_cycles = hold_cycles;
    const pm3r_machine *m = &pm3r_machine_by_name("default")->machine;
    assert_int_equal(pm3r_drive_init(&drive, &c, m, &p), PM3R_DRIVE_OK);
    fake_port_plant(&port, pm3r_machine_axis_inertia(m, 0u), 1e-4, c.encoder_cpr, theta0);
    port.plant_load = -tau0;
    assert_int_equal(pm3r_drive_start(&drive), PM3R_DRIVE_OK);
    send_wrench(&drive, &port);
    return theta0;
}

static void setpoint_at(uint16_t seq, uint32_t t_us, const double v[4][3])
{
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, seq, t_us, v[0], v[1], v[2], v[3]), 0);
    fake_send_frame(&drive, &port, &f);
}

static void home_setpoint(uint16_t seq, uint32_t t_us)
{
    const double v[4][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
    setpoint_at(seq, t_us, v);
}

/* A slow coning (a tenth of the built-in one's amplitude, from its start). */
static void coning_setpoint(uint16_t seq, uint32_t t_us)
{
    double v[4][3];
    fake_coning((double)t_us * 1e-6, v);
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            v[q][i] *= 0.1;
        }
    }
    setpoint_at(seq, t_us, v);
}

static struct pm3r_can_servo_1_t servo_frame(size_t index)
{
    const pm3r_can_frame *f = fake_port_find_id(&port, PM3R_CAN_SERVO_1_FRAME_ID, index);
    assert_non_null(f);
    assert_int_equal(f->len, PM3R_CAN_SERVO_1_LENGTH);
    struct pm3r_can_servo_1_t sv;
    assert_int_equal(pm3r_can_servo_1_unpack(&sv, f->data, f->len), 0);
    return sv;
}

static void send_set_ff(pm3r_drive *d, fake_port *f, unsigned torque, unsigned friction, unsigned token)
{
    const struct pm3r_can_command_1_t c = {.command = PM3R_DRIVE_CMD_SET_FF, .token = (uint8_t)token,
                                           .ff_torque = (uint8_t)torque, .ff_friction = (uint8_t)friction};
    uint8_t buf[PM3R_CAN_COMMAND_1_LENGTH];
    assert_true(pm3r_can_command_1_pack(buf, &c, sizeof buf) > 0);
    pm3r_can_frame fr;
    memset(&fr, 0, sizeof fr);
    fr.id = PM3R_DRIVE_ID_COMMAND + d->config.node;
    fr.len = (uint8_t)sizeof buf;
    fr.flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
    memcpy(fr.data, buf, sizeof buf);
    fake_send_frame(d, f, &fr);
}

static struct pm3r_can_heartbeat_1_t last_heartbeat(const fake_port *f)
{
    struct pm3r_can_heartbeat_1_t hb;
    assert_int_equal(fake_port_heartbeat(f, PM3R_CAN_HEARTBEAT_1_FRAME_ID, FAKE_LAST, &hb), 0);
    return hb;
}

/* Init: a closed-loop drive needs the port's encoder and torque, and bounded gains. */
static void test_init(void **s)
{
    (void)s;
    pm3r_port p;
    fake_port_init(&port, &p);
    const pm3r_machine *m = &pm3r_machine_by_name("default")->machine;
    pm3r_drive_config c;
    pm3r_drive_config_default(&c);
    assert_int_equal(c.closed_loop, 0u); /* open loop is the default */
    c.closed_loop = 1u;
    pm3r_port missing[2] = {p, p}; /* without the encoder, without the torque output */
    missing[0].axis.encoder_read = NULL;
    missing[1].axis.torque_write = NULL;
    for (size_t i = 0; i < 2; ++i) {
        assert_int_equal(pm3r_drive_init(&drive, &c, m, &missing[i]), PM3R_DRIVE_ERR_PORT);
    }
    /* Open loop does without them. */
    c.closed_loop = 0u;
    assert_int_equal(pm3r_drive_init(&drive, &c, m, &missing[1]), PM3R_DRIVE_OK);
    c.closed_loop = 1u;
    const double bad_kp[3] = {0.0, 400.0, nan("")}; /* 400 > pi fv */
    for (int i = 0; i < 3; ++i) {
        pm3r_drive_config b = c;
        b.kp = bad_kp[i];
        assert_int_equal(pm3r_drive_init(&drive, &b, m, &p), PM3R_DRIVE_ERR_CONFIG);
    }
    pm3r_drive_config b = c;
    b.fv = 3000.0; /* past 1 / (4 T) at 10 kHz */
    assert_int_equal(pm3r_drive_init(&drive, &b, m, &p), PM3R_DRIVE_ERR_CONFIG);
    b = c;
    b.encoder_cpr = 100u;
    assert_int_equal(pm3r_drive_init(&drive, &b, m, &p), PM3R_DRIVE_ERR_CONFIG);
    b = c;
    b.cycle_period_us = 101u; /* odd: no whole half cycle */
    assert_int_equal(pm3r_drive_init(&drive, &b, m, &p), PM3R_DRIVE_ERR_CONFIG);
    b = c;
    b.following_error_max = 0.0;
    assert_int_equal(pm3r_drive_init(&drive, &b, m, &p), PM3R_DRIVE_ERR_CONFIG);
    /* A machine without a torque limit. */
    pm3r_machine no_peak = *m;
    no_peak.chain[0].torque_peak = 0.0;
    assert_int_equal(pm3r_drive_init(&drive, &c, &no_peak, &p), PM3R_DRIVE_ERR_MACHINE);
    assert_int_equal(pm3r_drive_init(&drive, &c, m, &p), PM3R_DRIVE_OK);
}

/* The reflected inertia, by hand from default.json: rotor 3e-5 + screw 2e-5 + (0.005 / 2 pi)^2
 * (1.2 + 0.6) kg*m^2. */
static void test_axis_inertia(void **s)
{
    (void)s;
    const pm3r_machine *m = &pm3r_machine_by_name("default")->machine;
    const double r = 0.005 / TWO_PI;
    assert_true(fabs(pm3r_machine_axis_inertia(m, 0u) - (3e-5 + 2e-5 + r * r * 1.8)) < 1e-18);
    assert_true(pm3r_machine_axis_inertia(m, 3u) == 0.0);
}

/* Lockstep: every cycle reads one count and writes one torque (10 per 1 ms setpoint, one for
 * the first), a Servo frame follows each Status with the same seq and time, and its fields are
 * that cycle's: theta_meas the count read, tau_motor the torque written, tau_mean the mean of
 * the torques written since the previous Servo frame. The axis follows the coning within a
 * small error. Both variants. */
static void test_lockstep_cycle(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        const pm3r_drive_variant variant = v ? PM3R_DRIVE_Q31 : PM3R_DRIVE_F32;
        (void)closed_drive(variant, PM3R_DRIVE_LOCKSTEP);
        assert_int_equal(port.torque_writes, 0u);
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 2u);
        assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
        const uint32_t cpr = drive.config.encoder_cpr;
        double worst = 0.0;
        for (uint16_t k = 0; k < 200u; ++k) {
            const size_t before = port.torque_writes;
            coning_setpoint(k, 1000u * k);
            assert_int_equal(port.torque_writes - before, k == 0u ? 1u : 10u);
            assert_int_equal(port.encoder_reads, port.torque_writes);
            const struct pm3r_can_servo_1_t sv = servo_frame(k);
            assert_int_equal(sv.seq, k);
            assert_int_equal(sv.time_us, 1000u * k);
            assert_int_equal(sv.hold, 0u);
            assert_int_equal(sv.ff_torque, 1u);
            assert_int_equal(sv.ff_friction, 1u);
            /* The angle of the last count read, 2^-20 rad (within the rounding of its format). */
            const double theta = (double)drive.count * TWO_PI / (double)cpr;
            assert_true(fabs(ldexp((double)sv.theta_meas, -20) - theta) < (v ? 2e-6 : 1e-5));
            /* The last torque written: the port's unit is the Servo frame's (2^-27 N*m). */
            assert_int_equal(port.torque_raw[port.torque_writes - 1u], sv.tau_motor);
            double sum = 0.0;
            for (size_t i = before; i < port.torque_writes; ++i) {
                sum += fake_port_torque(&port, i);
            }
            const double mean = sum / (double)(port.torque_writes - before);
            assert_true(fabs(ldexp((double)sv.tau_mean, -27) - mean) < 1e-6);
            assert_true((port.torque_flags[port.torque_writes - 1u] & PM3R_TORQUE_ACTIVE) != 0u);
            worst = fmax(worst, fabs(ldexp((double)sv.following_error, -28)));
        }
        /* Status and Servo in pairs, in that order. */
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 200u);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_SERVO_1_FRAME_ID), 200u);
        for (size_t i = 0; i + 1u < port.tx_count; ++i) {
            if (port.tx[i].id == PM3R_CAN_STATUS_1_FRAME_ID) {
                assert_int_equal(port.tx[i + 1u].id, PM3R_CAN_SERVO_1_FRAME_ID);
            }
        }
        assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
        if (!(worst < 0.05)) {
            fail_msg("variant %d: following error up to %.3g rad", v, worst);
        }
    }
}

/* SET_FF in every state (BOOT, IDLE, ENABLED, FAULT) and in open loop: accepted, the switches
 * taken; an out-of-range value refused as INVALID. */
static void test_set_ff_every_state(void **s)
{
    (void)s;
    pm3r_port p;
    pm3r_drive_config c;
    fake_port_alone(&port, &p, &c);
    c.closed_loop = 1u;
    assert_int_equal(pm3r_drive_init(&drive, &c, &pm3r_machine_by_name("default")->machine, &p), 0);
    send_set_ff(&drive, &port, 0u, 1u, 10u); /* BOOT */
    assert_int_equal(last_heartbeat(&port).last_result, PM3R_DRIVE_RESULT_OK);
    assert_int_equal(drive.ff_torque, 0u);
    assert_int_equal(drive.ff_friction, 1u);
    (void)closed_drive(PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP);
    const unsigned sets[4][2] = {{0u, 0u}, {1u, 0u}, {0u, 1u}, {1u, 1u}};
    for (int state = 0; state < 3; ++state) {
        if (state == 1) {
            fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
            home_setpoint(0u, 0u);
            assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
        }
        if (state == 2) {
            port.encoder_silent = 1;
            home_setpoint(1u, 1000u);
            assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
            port.encoder_silent = 0;
        }
        for (int i = 0; i < 4; ++i) {
            send_set_ff(&drive, &port, sets[i][0], sets[i][1], (unsigned)(20 + i));
            const struct pm3r_can_heartbeat_1_t hb = last_heartbeat(&port);
            assert_int_equal(hb.last_command, PM3R_DRIVE_CMD_SET_FF);
            assert_int_equal(hb.last_result, PM3R_DRIVE_RESULT_OK);
            assert_int_equal(drive.ff_torque, sets[i][0]);
            assert_int_equal(drive.ff_friction, sets[i][1]);
            assert_int_equal(drive.loop.f32.ff_torque, sets[i][0]);
        }
    }
    /* An ff value past its 1-bit range cannot be packed; a raw byte with the command out of
     * range is refused as INVALID, the switches unchanged. */
    pm3r_can_frame f;
    fake_command(&f, 1u, PM3R_DRIVE_CMD_REQUEST_STATUS + 1u, 0u, 0u, 30u);
    fake_send_frame(&drive, &port, &f);
    assert_int_equal(last_heartbeat(&port).last_result, PM3R_DRIVE_RESULT_INVALID);
    assert_int_equal(drive.ff_torque, 1u);
    /* Open loop takes it too (no effect on its outputs). */
    assert_int_equal(fake_drive_init(&open_drive, &open_port, 1u, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    send_set_ff(&open_drive, &open_port, 0u, 0u, 31u);
    assert_int_equal(last_heartbeat(&open_port).last_result, PM3R_DRIVE_RESULT_OK);
    assert_int_equal(open_drive.ff_torque, 0u);
}

/* Bumpless SET_FF while holding home against a load the torque FF carries (gravity and a 200 N*m
 * moment about x, about 0.4 N*m on the axis): switching the torque FF off, then on, moves the
 * written torque by at most 2 |load| T / 10 ms per cycle (the ramp's share, doubled for the
 * loop's reaction) plus the dither of the encoder's quantisation at rest (one count's change of
 * the speed estimate: Kv 2 pi / (cpr T), 2.0e-3 N*m, taken 1.5 times), where an unramped switch
 * steps it by |load|; the Servo frame reports the switch. */
static void test_set_ff_bumpless(void **s)
{
    (void)s;
    moment_x = 200.0;
    for (int v = 0; v < 2; ++v) {
        (void)closed_drive(v ? PM3R_DRIVE_Q31 : PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP);
        const double load = -port.plant_load;
        if (!(fabs(load) > 0.3)) {
            fail_msg("load %.4g N*m", load);
        }
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
        uint16_t seq = 0u;
        for (; seq < 50u; ++seq) {
            home_setpoint(seq, 1000u * seq);
        }
        const size_t from = port.torque_writes;
        send_set_ff(&drive, &port, 0u, 1u, 3u);
        for (; seq < 150u; ++seq) {
            home_setpoint(seq, 1000u * seq);
        }
        assert_int_equal(servo_frame(seq - 1u).ff_torque, 0u);
        send_set_ff(&drive, &port, 1u, 1u, 4u);
        for (; seq < 250u; ++seq) {
            home_setpoint(seq, 1000u * seq);
        }
        assert_int_equal(servo_frame(seq - 1u).ff_torque, 1u);
        double worst = 0.0;
        for (size_t i = from; i < port.torque_writes; ++i) {
            worst = fmax(worst, fabs(fake_port_torque(&port, i) - fake_port_torque(&port, i - 1u)));
        }
        const double kv = pm3r_machine_axis_inertia(&pm3r_machine_by_name("default")->machine, 0u) * TWO_PI * 100.0;
        const double dither = 1.5 * kv * TWO_PI / ((double)drive.config.encoder_cpr * 1e-4);
        const double bound = 2.0 * fabs(load) * 1e-4 / 0.01 + dither;
        assert_true(bound < 0.1 * fabs(load));
        if (!(worst <= bound)) {
            fail_msg("variant %d: torque step %.3g N*m at a switch (bound %.3g, load %.3g)", v, worst, bound, load);
        }
        assert_true(fabs(fake_port_torque(&port, port.torque_writes - 1u) - load) < 1e-3 * fabs(load) + 1e-4);
        assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    }
    moment_x = 0.0;
}

/* A closed-loop lockstep drive of variant v (0 f32, 1 q31) on the rigid axis, enabled and
 * following the slow coning for n setpoints at 1 kHz; returns the next seq. */
static uint16_t streaming(int v, uint16_t n)
{
    (void)closed_drive(v ? PM3R_DRIVE_Q31 : PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    for (uint16_t seq = 0u; seq < n; ++seq) {
        coning_setpoint(seq, 1000u * seq);
    }
    return n;
}

/* A silent encoder: fault ENCODER in that cycle (Fault frame, detail the port's 0); the drive
 * goes on writing the hold's torque, flagged HOLD, and in lockstep each setpoint in FAULT
 * still runs its 10 cycles and is answered by Status and Servo (hold 1, FF off). When the
 * encoder answers again the axis is brought back to the angle of the fault and held there. */
static void test_encoder_loss_and_hold(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        uint16_t seq = streaming(v, 100u);
        const int32_t at_fault = drive.count;
        port.encoder_silent = 1;
        const size_t writes = port.torque_writes;
        coning_setpoint(seq, 1000u * seq);
        ++seq;
        assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
        assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_ENCODER);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_FAULT_1_FRAME_ID), 1u);
        struct pm3r_can_fault_1_t ft;
        assert_int_equal(fake_port_fault(&port, PM3R_CAN_FAULT_1_FRAME_ID, 0u, &ft), 0);
        assert_int_equal(ft.fault, PM3R_DRIVE_FAULT_ENCODER);
        assert_int_equal(ft.detail, 0);
        /* The faulted setpoint still ran its cycles: the hold writes on. */
        assert_int_equal(port.torque_writes - writes, 10u);
        assert_true((port.torque_flags[port.torque_writes - 1u] & PM3R_TORQUE_HOLD) != 0u);
        port.encoder_silent = 0;
        const size_t servos = fake_port_count_id(&port, PM3R_CAN_SERVO_1_FRAME_ID);
        for (int k = 0; k < 300; ++k, ++seq) {
            const size_t before = port.torque_writes;
            coning_setpoint(seq, 1000u * seq);
            assert_int_equal(port.torque_writes - before, 10u);
        }
        assert_int_equal(drive.cnt.refused, 300u);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_SERVO_1_FRAME_ID), servos + 300u);
        const struct pm3r_can_servo_1_t sv = servo_frame(servos + 299u);
        assert_int_equal(sv.hold, 1u);
        assert_int_equal(sv.ff_torque, 0u);
        assert_int_equal(sv.ff_friction, 0u);
        assert_true(ldexp((double)sv.tau_ff, -27) == 0.0);
        /* Back at the angle of the fault (the last count read before it), at rest. */
        const double held = (double)at_fault * TWO_PI / (double)drive.config.encoder_cpr;
        if (!(fabs(port.plant_theta - held) < 1e-4 && fabs(port.plant_omega) < 1e-2)) {
            fail_msg("variant %d: %.6g rad from the hold angle, %.3g rad/s", v, port.plant_theta - held,
                     port.plant_omega);
        }
        /* CLEAR_FAULT: motor off, torque 0 not active (real time ticks would write it; in
         * lockstep no cycle runs in IDLE). */
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_CLEAR_FAULT, 5u);
        assert_int_equal(drive.state, PM3R_DRIVE_IDLE);
    }
}

/* A load past the motor's peak runs the axis away: FOLLOWING_ERROR once |e| > 1 rad (the
 * default), with the error in the Fault frame's detail (2^-20 rad); with the load gone, the
 * hold brings the axis back to the angle where the fault was raised. */
static void test_following_error(void **s)
{
    (void)s;
    (void)closed_drive(PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    uint16_t seq = 0u;
    for (; seq < 20u; ++seq) {
        home_setpoint(seq, 1000u * seq);
    }
    const double gravity = port.plant_load;
    port.plant_load = gravity - 6.0; /* N*m, past the 3.8 peak */
    for (; seq < 500u && drive.state == PM3R_DRIVE_ENABLED; ++seq) {
        home_setpoint(seq, 1000u * seq);
    }
    assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
    assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_FOLLOWING_ERROR);
    struct pm3r_can_fault_1_t ft;
    assert_int_equal(fake_port_fault(&port, PM3R_CAN_FAULT_1_FRAME_ID, 0u, &ft), 0);
    const double e = ldexp((double)ft.detail, -20);
    assert_true(fabs(e) > 1.0 && fabs(e) < 1.1); /* just over: one cycle's motion past it */
    /* The torque was at the motor's peak (and never past it) while running away. */
    size_t at_peak = 0u;
    for (size_t i = 0; i < port.torque_writes; ++i) {
        const double tau = fabs(fake_port_torque(&port, i));
        assert_true(tau <= 3.8 + ldexp(1.0, -24));
        at_peak += tau >= 3.8 - ldexp(1.0, -24);
    }
    assert_true(at_peak > 10u);
    const double held = (double)drive.loop.f32.theta_hold;
    port.plant_load = gravity;
    for (int k = 0; k < 400; ++k, ++seq) {
        home_setpoint(seq, 1000u * seq);
    }
    assert_true(fabs(port.plant_theta - held) < 1e-4);
}

/* Real time: each tick is a cycle with one read and one write; before the first setpoint
 * the hold (flag HOLD) holds the axis where ENABLE found it; a tick whose encoder is silent
 * faults ENCODER. Open loop: no read, no write, no Servo frame. */
static void test_realtime_and_open_loop(void **s)
{
    (void)s;
    const double theta0 = closed_drive(PM3R_DRIVE_F32, PM3R_DRIVE_REALTIME);
    for (int k = 0; k < 5; ++k) {
        assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
    }
    assert_int_equal(port.torque_writes, 5u);
    assert_int_equal(port.torque_flags[4], 0u); /* IDLE: motor off */
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    for (int k = 0; k < 20; ++k) {
        assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
    }
    assert_int_equal(port.torque_writes, 25u);
    assert_int_equal(port.torque_flags[24], PM3R_TORQUE_ACTIVE | PM3R_TORQUE_HOLD);
    /* Held where the first ENABLED cycle found the axis (which fell a little under its load
     * while the motor was off). */
    const double held = (double)drive.loop.f32.theta_hold;
    assert_true(fabs(held - theta0) < 1e-3);
    for (int k = 0; k < 2000; ++k) {
        assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
    }
    if (drive.state != PM3R_DRIVE_FAULT) {
        fail_msg("state %d now %u enabled_at %u next %u", (int)drive.state, drive.now_us, drive.enabled_at_us, drive.next_cycle_us);
    }
    assert_true(fabs(port.plant_theta - held) < 1e-4);
    (void)closed_drive(PM3R_DRIVE_F32, PM3R_DRIVE_REALTIME);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    for (int k = 0; k < 3; ++k) {
        assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
    }
    port.encoder_silent = 1;
    assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
    assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
    assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_ENCODER);

    assert_int_equal(fake_drive_init(&open_drive, &open_port, 1u, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    fake_send_command(&open_drive, &open_port, PM3R_DRIVE_CMD_ENABLE, 1u);
    for (uint16_t k = 0; k < 20u; ++k) {
        pm3r_can_frame f;
        assert_int_equal(fake_setpoint(&f, k, 1000u * k, kZero, kZero, kZero, kZero), 0);
        fake_send_frame(&open_drive, &open_port, &f);
    }
    assert_int_equal(open_port.encoder_reads, 0u);
    assert_int_equal(open_port.torque_writes, 0u);
    assert_int_equal(fake_port_count_id(&open_port, PM3R_CAN_SERVO_1_FRAME_ID), 0u);
}

/* The last count the fake port gave, and the one before. */
static void last_reads(int32_t *last, int32_t *before)
{
    assert_true(port.encoder_logged >= 2u && port.encoder_logged <= FAKE_PORT_TORQUE_MAX);
    *last = port.encoder_log[port.encoder_logged - 1u];
    *before = port.encoder_log[port.encoder_logged - 2u];
}

/* encoder_hold_cycles = 3, real time, both variants: with the axis turning, up to 3 silent
 * cycles in a row run on the count predicted from the last speed (the last count read plus
 * one step, the difference of the last two reads, per silent cycle), each counted, no fault;
 * a count read again ends the run (the next step is the motion since the last read over the
 * 4 cycles, rounded toward zero), and the next run may again be 3 long; the 4th silent cycle
 * in a row faults ENCODER. A port error is no missing count: it faults at once. 0 (the
 * default) faults in the first silent cycle (test_realtime_and_open_loop); above
 * PM3R_DRIVE_ENCODER_HOLD_MAX the configuration is refused. */
static void test_encoder_hold(void **s)
{
    (void)s;
    hold_cycles = 3u;
    for (int v = 0; v < 2; ++v) {
        (void)closed_drive(v ? PM3R_DRIVE_Q31 : PM3R_DRIVE_F32, PM3R_DRIVE_REALTIME);
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
        port.plant_omega = 200.0; /* rad/s: about 3,300 counts of 2^20 a 100 us cycle */
        for (int k = 0; k < 3; ++k) {
            assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
        }
        int32_t last, before;
        last_reads(&last, &before);
        const int32_t step = (int32_t)((uint32_t)last - (uint32_t)before);
        assert_true(step > 1000);
        port.encoder_silent = 1;
        for (uint32_t k = 1u; k <= 3u; ++k) {
            assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
            assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
            assert_int_equal(drive.count, (int32_t)((uint32_t)last + k * (uint32_t)step));
            assert_int_equal(drive.encoder_held, k);
        }
        port.encoder_silent = 0;
        assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
        const int32_t fresh = port.encoder_log[port.encoder_logged - 1u];
        assert_int_equal(drive.count, fresh);
        const int32_t moved = (int32_t)((uint32_t)fresh - (uint32_t)last);
        const int32_t step4 = moved / 4; /* C rounds toward zero */
        port.encoder_silent = 1;
        for (uint32_t k = 1u; k <= 3u; ++k) {
            assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
            assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
            assert_int_equal(drive.count, (int32_t)((uint32_t)fresh + k * (uint32_t)step4));
        }
        assert_int_equal(drive.encoder_held, 6u);
        assert_int_equal(drive.held_longest, 3u);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_FAULT_1_FRAME_ID), 0u);
        assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
        assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
        assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_ENCODER);
        assert_int_equal(drive.encoder_held, 6u);
        port.encoder_silent = 0;

        /* A port error: ENCODER at once, nothing held. */
        (void)closed_drive(v ? PM3R_DRIVE_Q31 : PM3R_DRIVE_F32, PM3R_DRIVE_REALTIME);
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
        for (int k = 0; k < 3; ++k) {
            assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
        }
        port.encoder_silent = 1;
        port.encoder_error = PM3R_PORT_ERR_IO;
        assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
        assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
        assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_ENCODER);
        assert_int_equal(drive.encoder_held, 0u);
        port.encoder_silent = 0;
        port.encoder_error = 0;
    }
    /* The bound. */
    pm3r_port p;
    pm3r_drive_config c;
    fake_port_alone(&port, &p, &c);
    c.closed_loop = 1u;
    c.encoder_hold_cycles = (uint16_t)(PM3R_DRIVE_ENCODER_HOLD_MAX + 1u);
    const pm3r_machine *m = &pm3r_machine_by_name("default")->machine;
    assert_int_equal(pm3r_drive_init(&drive, &c, m, &p), PM3R_DRIVE_ERR_CONFIG);
    c.encoder_hold_cycles = (uint16_t)PM3R_DRIVE_ENCODER_HOLD_MAX;
    assert_int_equal(pm3r_drive_init(&drive, &c, m, &p), PM3R_DRIVE_OK);
    hold_cycles = 0u;
}

/* The q31 drive's closed-loop cycle against the float one's on the same counts: the float
 * drive follows the slow coning on the fake port's rigid axis, every count it reads logged;
 * a q31 drive on a port without a plant is handed those very counts, cycle by cycle, and the
 * same setpoints. With the counts equal, the two torques differ only by the q31 arithmetic:
 * the cores' torques (each within its tolerance of the reference, pm3r_vec_tol_q31 and _f32:
 * (1e-3 + 1e-4) of the peak core torque), and through the loops the cores' positions and speeds
 * (q within 5e-7 + 1e-7 m of each other, qd within (1e-4 + 1e-5) of the peak speed) times
 * 2 pi / lead and the gains Kv (speed) and Kp Kv (position); the integral takes Ki T of that
 * position and speed difference each cycle (the twin's loop is not closed: its counts do not
 * answer its torque), over the cycles run. Measured: 4.7e-4 N*m apart at most after 1,491
 * cycles, 3.5% of the bound, growing from 3e-5 N*m through the twin's open integral; the
 * difference is the float loops' angle resolution at 71 rad (7.6e-6 rad, docs/servo.md),
 * constant while the axis barely moves. */
static pm3r_drive twin;
static fake_port twin_port;

static void test_q31_torque_matches_f32(void **s)
{
    (void)s;
    (void)closed_drive(PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP);
    pm3r_port p;
    fake_port_init(&twin_port, &p);
    pm3r_drive_config c = drive.config;
    c.variant = PM3R_DRIVE_Q31;
    const pm3r_machine *m = &pm3r_machine_by_name("default")->machine;
    assert_int_equal(pm3r_drive_init(&twin, &c, m, &p), PM3R_DRIVE_OK);
    assert_int_equal(pm3r_drive_start(&twin), PM3R_DRIVE_OK);
    send_wrench(&twin, &twin_port);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 2u);
    fake_send_command(&twin, &twin_port, PM3R_DRIVE_CMD_ENABLE, 2u);
    const uint16_t n = 150u;
    double peak_tau = 0.0, peak_dq = 0.0;
    for (uint16_t k = 0; k < n; ++k) {
        const size_t before = port.encoder_logged;
        coning_setpoint(k, 1000u * k);
        for (size_t i = before; i < port.encoder_logged; ++i) {
            assert_int_equal(fake_port_encoder_push(&twin_port, port.encoder_log[i]), 0);
        }
        double v[4][3];
        fake_coning((double)k * 1e-3, v);
        for (int q = 0; q < 4; ++q) {
            for (int i = 0; i < 3; ++i) {
                v[q][i] *= 0.1;
            }
        }
        pm3r_can_frame f;
        assert_int_equal(fake_setpoint(&f, k, 1000u * k, v[0], v[1], v[2], v[3]), 0);
        fake_send_frame(&twin, &twin_port, &f);
        assert_int_equal(twin_port.enc_count, 0u); /* one count a cycle, as the float drive */
        peak_tau = fmax(peak_tau, fabs(ldexp((double)drive.last.tau, -PM3R_WIRE_FB_TAU)));
        peak_dq = fmax(peak_dq, fabs(ldexp((double)drive.last.qd, -PM3R_WIRE_FB_QD)));
    }
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    assert_int_equal(twin.state, PM3R_DRIVE_ENABLED);
    const size_t cycles = port.torque_writes;
    assert_int_equal(twin_port.torque_writes, cycles);
    assert_true(cycles == 1u + 10u * (n - 1u));
    const double lead = m->chain[0].lead, rpm = TWO_PI / lead;
    const double kv = pm3r_machine_axis_inertia(m, 0u) * TWO_PI * c.fv, ki = kv * TWO_PI * c.fi;
    const double dtheta = rpm * (pm3r_vec_tol_q31.q_abs + pm3r_vec_tol_f32.q_abs);
    const double domega = rpm * (pm3r_vec_tol_q31.kin_rel + pm3r_vec_tol_f32.kin_rel) * peak_dq;
    const double de_v = domega + c.kp * dtheta;
    const double base = (pm3r_vec_tol_q31.tau_rel + pm3r_vec_tol_f32.tau_rel) * peak_tau + kv * de_v;
    double worst = 0.0, worst_abs = 0.0;
    for (size_t i = 0; i < cycles; ++i) {
        assert_int_equal(twin_port.torque_flags[i], port.torque_flags[i]);
        const double bound = base + ki * 1e-4 * (double)(i + 1u) * de_v + ldexp(1.0, -24);
        const double d = fabs(fake_port_torque(&twin_port, i) - fake_port_torque(&port, i));
        worst = fmax(worst, d / bound);
        worst_abs = fmax(worst_abs, d);
        if (!(d <= bound)) {
            fail_msg("cycle %zu: q31 %.9f f32 %.9f N*m, apart %.3g > %.3g", i, fake_port_torque(&twin_port, i),
                     fake_port_torque(&port, i), d, bound);
        }
    }
    print_message("q31 vs f32 closed loop, %zu cycles on the same counts: torques up to %.3g N*m apart "
                  "(peak core torque %.3g), worst / bound %.3f\n",
                  cycles, worst_abs, peak_tau, worst);
}

/* The compact profile in closed loop: Compact_1 carries the following error that Servo_1
 * carries in the verification profile (the same deterministic run twice), to half an LSB of
 * its 2^-11 rad; no Servo_1 but after the requested full status, whose tau_mean is the
 * verification run's (the mean since the previous answer, one setpoint period). */
static void test_compact_following_error(void **s)
{
    (void)s;
    enum { N = 120, ASK = 60 };
    for (int v = 0; v < 2; ++v) {
        const pm3r_drive_variant variant = v ? PM3R_DRIVE_Q31 : PM3R_DRIVE_F32;
        double full[N];
        int32_t full_mean[N];
        for (int profile = 0; profile < 2; ++profile) {
            (void)closed_drive(variant, PM3R_DRIVE_LOCKSTEP);
            if (profile == PM3R_DRIVE_PROFILE_COMPACT) {
                const struct pm3r_can_command_1_t c = {
                    .command = PM3R_DRIVE_CMD_SET_MODE,
                    .output_mode = PM3R_DRIVE_MODE_FEEDFORWARD,
                    .profile = PM3R_DRIVE_PROFILE_COMPACT,
                    .token = 3u,
                };
                pm3r_can_frame f;
                memset(&f, 0, sizeof f);
                f.id = PM3R_CAN_COMMAND_1_FRAME_ID;
                f.len = PM3R_CAN_COMMAND_1_LENGTH;
                f.flags = PM3R_CAN_FLAG_FD;
                (void)pm3r_can_command_1_pack(f.data, &c, sizeof f.data);
                fake_send_frame(&drive, &port, &f);
                assert_int_equal(last_heartbeat(&port).last_result, PM3R_DRIVE_RESULT_OK);
            }
            fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 2u);
            double worst = 0.0;
            for (uint16_t k = 0; k < N; ++k) {
                if (profile == PM3R_DRIVE_PROFILE_COMPACT && k == ASK) {
                    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_REQUEST_STATUS, 4u);
                }
                coning_setpoint(k, 1000u * k);
                if (profile == PM3R_DRIVE_PROFILE_VERIFICATION) {
                    full[k] = ldexp((double)servo_frame(k).following_error, -28);
                    full_mean[k] = servo_frame(k).tau_mean;
                    continue;
                }
                if (k == ASK) {
                    assert_int_equal(fake_port_count_id(&port, PM3R_CAN_SERVO_1_FRAME_ID), 1u);
                    assert_true(fabs(ldexp((double)servo_frame(0).following_error, -28) - full[k]) == 0.0);
                    /* tau_mean over the cycles since the previous answer (a Compact frame
                     * here): the very mean the verification run's Servo_1 had. */
                    assert_int_equal(servo_frame(0).tau_mean, full_mean[k]);
                    assert_true(full_mean[k] != full_mean[k - 1]);
                    continue;
                }
                const size_t n = fake_port_count_id(&port, PM3R_CAN_COMPACT_1_FRAME_ID);
                const pm3r_can_frame *f = fake_port_find_id(&port, PM3R_CAN_COMPACT_1_FRAME_ID, n - 1u);
                struct pm3r_can_compact_1_t c;
                assert_int_equal(pm3r_can_compact_1_unpack(&c, f->data, f->len), 0);
                assert_int_equal(c.seq, k & 0xFFu);
                const double e = ldexp((double)c.following_error, -11);
                if (!(fabs(e - full[k]) <= ldexp(1.0, -12))) {
                    fail_msg("variant %d, setpoint %u: %.9g rad, Servo_1 had %.9g", v, k, e, full[k]);
                }
                worst = fmax(worst, fabs(full[k]));
            }
            if (profile == PM3R_DRIVE_PROFILE_COMPACT) {
                assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 1u);
                assert_int_equal(fake_port_count_id(&port, PM3R_CAN_SERVO_1_FRAME_ID), 1u);
                assert_int_equal(fake_port_count_id(&port, PM3R_CAN_COMPACT_1_FRAME_ID), N - 1u);
                /* Not a comparison of zeros: the loops had an error of several LSBs to carry. */
                assert_true(worst > ldexp(1.0, -9));
            }
        }
    }
}

/* The power stage faults mid-stream (pm3r_port_axis.fault): fault POWER_STAGE in the next
 * cycle with the power stage's code as detail, and from that cycle on torque 0 with the motor
 * off (no hold: there is no power to hold with), in every later cycle the setpoints in FAULT
 * still run; the Servo frame says tau_motor 0. Both variants. */
static void test_power_stage_fault(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        uint16_t seq = streaming(v, 50u);
        assert_true(port.torque_raw[port.torque_writes - 1u] != 0); /* the premise: a load */
        const size_t writes = port.torque_writes;
        port.power_fault = 77;
        for (int k = 0; k < 5; ++k, ++seq) {
            coning_setpoint(seq, 1000u * seq);
        }
        assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
        assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_POWER_STAGE);
        struct pm3r_can_fault_1_t ft;
        assert_int_equal(fake_port_fault(&port, PM3R_CAN_FAULT_1_FRAME_ID, 0u, &ft), 0);
        assert_int_equal(ft.fault, PM3R_DRIVE_FAULT_POWER_STAGE);
        assert_int_equal(ft.detail, 77);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_FAULT_1_FRAME_ID), 1u);
        /* Every cycle from the fault's on: torque 0, not active (the setpoints in FAULT still
         * ran their 10 cycles each). */
        assert_int_equal(port.torque_writes - writes, 50u);
        for (size_t i = writes; i < port.torque_writes; ++i) {
            assert_int_equal(port.torque_raw[i], 0);
            assert_int_equal(port.torque_flags[i], 0u);
        }
        const struct pm3r_can_servo_1_t sv = servo_frame(fake_port_count_id(&port, PM3R_CAN_SERVO_1_FRAME_ID) - 1u);
        assert_int_equal(sv.tau_motor, 0);
        assert_int_equal(sv.hold, 1u);
    }
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_init),
               cmocka_unit_test(test_axis_inertia),
               cmocka_unit_test(test_lockstep_cycle),
               cmocka_unit_test(test_set_ff_every_state),
               cmocka_unit_test(test_set_ff_bumpless),
               cmocka_unit_test(test_encoder_loss_and_hold),
               cmocka_unit_test(test_following_error),
               cmocka_unit_test(test_compact_following_error),
               cmocka_unit_test(test_realtime_and_open_loop),
               cmocka_unit_test(test_encoder_hold),
               cmocka_unit_test(test_q31_torque_matches_f32),
               cmocka_unit_test(test_power_stage_fault))
