/* test_protocol_frames.c: the frames of firmware/protocol/pm3r.dbc through the C generated from
 * it (build/gen/protocol/pm3r_can.c) and the drive's own conversions (pm3r_wire.h).
 *   - every signal of every frame encodes and decodes to within half an LSB, over random
 *     values of its whole range, and every frame packs and unpacks to the same struct;
 *   - a raw value one LSB outside a signal's range is refused by its _is_in_range, the range's
 *     ends are accepted (the ranges below are the DBC's, typed again here as the spec);
 *   - every node's frame is at base + node (one copy of the functions serves all nodes), and
 *     the application's IDs, lengths and scales are the DBC's (so pm3r_wire.h is not a second definition);
 *   - the drive's float-to-wire conversion is within half an LSB and clamps (cantools' _encode
 *     casts an out-of-range value instead: undefined behaviour), and its Q-format shifts round
 *     to nearest (cases by hand). */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_wire.h"
#include "test_main.h"

/* ---- Signals: (message, signal, C type, DBC minimum, DBC maximum) ----------------------- */

/* 2^n for |n| <= 63 as a constant expression (the table below is a static initializer, where
 * a call such as ldexp is not one). */
#define P2(n)                                                                                \
    ((n) >= 0 ? (double)(UINT64_C(1) << ((n) >= 0 ? (n) : 0))                               \
              : 1.0 / (double)(UINT64_C(1) << ((n) < 0 ? -(n) : 0)))
#define SETPOINT(X)                                                                          \
    X(setpoint, seq, uint16_t, 0, 65535) X(setpoint, time_us, uint32_t, 0, 4294967295.0)     \
    X(setpoint, phi_x, int32_t, -0.5, 0.5) X(setpoint, phi_y, int32_t, -0.5, 0.5)            \
    X(setpoint, phi_z, int32_t, -0.5, 0.5) X(setpoint, dphi_x, int32_t, -10, 10)             \
    X(setpoint, dphi_y, int32_t, -10, 10) X(setpoint, dphi_z, int32_t, -10, 10)              \
    X(setpoint, ddphi_x, int32_t, -200, 200) X(setpoint, ddphi_y, int32_t, -200, 200)        \
    X(setpoint, ddphi_z, int32_t, -200, 200) X(setpoint, dddphi_x, int32_t, -1e4, 1e4)       \
    X(setpoint, dddphi_y, int32_t, -1e4, 1e4) X(setpoint, dddphi_z, int32_t, -1e4, 1e4)
#define WRENCH(X)                                                                            \
    X(wrench, force_x, int32_t, -5000, 5000) X(wrench, force_y, int32_t, -5000, 5000)        \
    X(wrench, force_z, int32_t, -5000, 5000) X(wrench, point_x, int32_t, -0.5, 0.5)          \
    X(wrench, point_y, int32_t, -0.5, 0.5) X(wrench, point_z, int32_t, -0.5, 0.5)            \
    X(wrench, moment_x, int32_t, -500, 500) X(wrench, moment_y, int32_t, -500, 500)          \
    X(wrench, moment_z, int32_t, -500, 500)
#define COMMAND(X)                                                                           \
    X(command_1, command, uint8_t, 0, 7) X(command_1, output_mode, uint8_t, 0, 1)            \
    X(command_1, decomp_stream, uint8_t, 0, 1) X(command_1, token, uint8_t, 0, 255)          \
    X(command_1, ff_torque, uint8_t, 0, 1) X(command_1, ff_friction, uint8_t, 0, 1)            \
    X(command_1, profile, uint8_t, 0, 1)                                                      \
    X(command_1, watchdog_ms, uint16_t, 0, 10000) X(command_1, lead_ms, uint8_t, 0, 1020)
/* Status values hold their whole int32 range: [-2^(31-fb), 2^(31-fb) - 2^-fb]. */
#define FULL_LO(fb) (-P2(31 - (fb)))
#define FULL_HI(fb) (P2(31 - (fb)) - P2(-(fb)))
#define STATUS(X)                                                                            \
    X(status_1, seq, uint16_t, 0, 65535) X(status_1, time_us, uint32_t, 0, 4294967295.0)     \
    X(status_1, state, uint8_t, 0, 3) X(status_1, output_mode, uint8_t, 0, 1)                \
    X(status_1, flag_saturated, uint8_t, 0, 1) X(status_1, flag_seq_gap, uint8_t, 0, 1)      \
    X(status_1, flag_underrun, uint8_t, 0, 1) X(status_1, fault, uint8_t, 0, 7)              \
    X(status_1, q, int32_t, FULL_LO(31), FULL_HI(31)) X(status_1, qd, int32_t, FULL_LO(28), FULL_HI(28))                     \
    X(status_1, qdd, int32_t, FULL_LO(24), FULL_HI(24)) X(status_1, tau, int32_t, FULL_LO(27), FULL_HI(27))                  \
    X(status_1, power, int32_t, FULL_LO(20), FULL_HI(20)) X(status_1, theta_cmd, int32_t, FULL_LO(20), FULL_HI(20))          \
    X(status_1, omega_cmd, int32_t, FULL_LO(17), FULL_HI(17)) X(status_1, tau_cmd, int32_t, FULL_LO(27), FULL_HI(27))        \
    X(status_1, compute_ns, uint32_t, 0, 4294967295.0)
#define DECOMP(X)                                                                            \
    X(decomp_1, seq, uint16_t, 0, 65535) X(decomp_1, time_us, uint32_t, 0, 4294967295.0)     \
    X(decomp_1, flag_saturated, uint8_t, 0, 1) X(decomp_1, tau_acc, int32_t, FULL_LO(27), FULL_HI(27))       \
    X(decomp_1, tau_vel, int32_t, FULL_LO(27), FULL_HI(27)) X(decomp_1, tau_grav, int32_t, FULL_LO(27), FULL_HI(27))         \
    X(decomp_1, tau_ext, int32_t, FULL_LO(27), FULL_HI(27)) X(decomp_1, tau_platform, int32_t, FULL_LO(27), FULL_HI(27))     \
    X(decomp_1, tau_strut, int32_t, FULL_LO(27), FULL_HI(27)) X(decomp_1, tau_slider, int32_t, FULL_LO(27), FULL_HI(27))     \
    X(decomp_1, tau_screw, int32_t, FULL_LO(27), FULL_HI(27)) X(decomp_1, tau_rotor, int32_t, FULL_LO(27), FULL_HI(27))
#define HEARTBEAT(X)                                                                         \
    X(heartbeat_1, state, uint8_t, 0, 3) X(heartbeat_1, output_mode, uint8_t, 0, 1)          \
    X(heartbeat_1, decomp_stream, uint8_t, 0, 1) X(heartbeat_1, variant, uint8_t, 0, 1)      \
    X(heartbeat_1, profile, uint8_t, 0, 1)                                                   \
    X(heartbeat_1, fault, uint8_t, 0, 7) X(heartbeat_1, core_status, int8_t, -8, 0)          \
    X(heartbeat_1, last_command, uint8_t, 0, 255) X(heartbeat_1, last_result, uint8_t, 0, 2) \
    X(heartbeat_1, token, uint8_t, 0, 255) X(heartbeat_1, node, uint8_t, 1, 3)               \
    X(heartbeat_1, time_us, uint32_t, 0, 4294967295.0)                                       \
    X(heartbeat_1, cnt_setpoints, uint16_t, 0, 65535)                                        \
    X(heartbeat_1, cnt_bad_length, uint16_t, 0, 65535)                                       \
    X(heartbeat_1, cnt_bad_range, uint16_t, 0, 65535)                                        \
    X(heartbeat_1, cnt_refused, uint16_t, 0, 65535)                                          \
    X(heartbeat_1, cnt_unknown_id, uint16_t, 0, 65535)                                       \
    X(heartbeat_1, cnt_seq_gap, uint16_t, 0, 65535)                                          \
    X(heartbeat_1, cnt_underrun, uint16_t, 0, 65535)                                         \
    X(heartbeat_1, cnt_tx_error, uint16_t, 0, 65535)                                         \
    X(heartbeat_1, param_id, uint32_t, 0, 4294967295.0)
#define FAULT(X)                                                                             \
    X(fault_1, fault, uint8_t, 0, 7) X(fault_1, core_status, int8_t, -8, 0)                  \
    X(fault_1, state_before, uint8_t, 0, 3) X(fault_1, seq, uint16_t, 0, 65535)              \
    X(fault_1, time_us, uint32_t, 0, 4294967295.0)                                           \
    X(fault_1, detail, int32_t, -2147483648.0, 2147483647.0)                                 \
    X(fault_1, param_id, uint32_t, 0, 4294967295.0)                                          \
    X(fault_1, peer_param_id, uint32_t, 0, 4294967295.0)
#define SERVO(X)                                                                             \
    X(servo_1, seq, uint16_t, 0, 65535) X(servo_1, time_us, uint32_t, 0, 4294967295.0)       \
    X(servo_1, ff_torque, uint8_t, 0, 1) X(servo_1, ff_friction, uint8_t, 0, 1)              \
    X(servo_1, torque_limited, uint8_t, 0, 1) X(servo_1, hold, uint8_t, 0, 1)                \
    X(servo_1, theta_meas, int32_t, FULL_LO(20), FULL_HI(20))                                \
    X(servo_1, following_error, int32_t, FULL_LO(28), FULL_HI(28))                           \
    X(servo_1, omega_meas, int32_t, FULL_LO(17), FULL_HI(17))                                \
    X(servo_1, tau_motor, int32_t, FULL_LO(27), FULL_HI(27))                                 \
    X(servo_1, tau_ff, int32_t, FULL_LO(27), FULL_HI(27))                                    \
    X(servo_1, tau_mean, int32_t, FULL_LO(27), FULL_HI(27))
#define SETPOINT_COMPACT(X)                                                                  \
    X(setpoint_compact, seq, uint8_t, 0, 255)                                                \
    X(setpoint_compact, time_us, uint16_t, 0, 65535)                                         \
    X(setpoint_compact, phi_x, int32_t, -0.5, 0.5) X(setpoint_compact, phi_y, int32_t, -0.5, 0.5) \
    X(setpoint_compact, phi_z, int32_t, -0.5, 0.5) X(setpoint_compact, dphi_x, int16_t, -10, 10) \
    X(setpoint_compact, dphi_y, int16_t, -10, 10) X(setpoint_compact, dphi_z, int16_t, -10, 10) \
    X(setpoint_compact, ddphi_x, int16_t, -200, 200)                                         \
    X(setpoint_compact, ddphi_y, int16_t, -200, 200)                                         \
    X(setpoint_compact, ddphi_z, int16_t, -200, 200)
/* Compact values hold their whole field: [-2^(bits-1-fb), 2^(bits-1-fb) - 2^-fb]. */
#define FIELD_LO(bits, fb) (-P2((bits) - 1 - (fb)))
#define FIELD_HI(bits, fb) (P2((bits) - 1 - (fb)) - P2(-(fb)))
#define COMPACT(X)                                                                           \
    X(compact_1, seq, uint8_t, 0, 255) X(compact_1, state, uint8_t, 0, 3)                    \
    X(compact_1, fault, uint8_t, 0, 7) X(compact_1, flag_saturated, uint8_t, 0, 1)           \
    X(compact_1, flag_seq_gap, uint8_t, 0, 1) X(compact_1, flag_underrun, uint8_t, 0, 1)     \
    X(compact_1, tau, int32_t, FIELD_LO(24, 19), FIELD_HI(24, 19))                           \
    X(compact_1, theta_cmd, int32_t, FIELD_LO(24, 20), FIELD_HI(24, 20))                     \
    X(compact_1, omega_cmd, int32_t, FIELD_LO(20, 7), FIELD_HI(20, 7))                       \
    X(compact_1, following_error, int16_t, FIELD_LO(12, 11), FIELD_HI(12, 11))
#define ALL(X)                                                                               \
    SETPOINT(X) WRENCH(X) COMMAND(X) STATUS(X) DECOMP(X) HEARTBEAT(X) FAULT(X) SERVO(X)      \
    SETPOINT_COMPACT(X) COMPACT(X)

/* Wrappers with one signature per signal. */
#define WRAP(m, s, T, lo, hi)                                                                \
    static int64_t enc_##m##_##s(double v) { return (int64_t)pm3r_can_##m##_##s##_encode(v); } \
    static double dec_##m##_##s(int64_t r) { return pm3r_can_##m##_##s##_decode((T)r); }      \
    static int rng_##m##_##s(int64_t r) { return pm3r_can_##m##_##s##_is_in_range((T)r); }
ALL(WRAP)

typedef struct signal_case {
    const char *name;
    int64_t (*enc)(double);
    double (*dec)(int64_t);
    int (*in_range)(int64_t);
    double lo, hi;            /* the DBC's range */
    int64_t type_lo, type_hi; /* the C type's */
} signal_case;

#define TYPE_LO(T)                                                                           \
    ((int64_t)_Generic((T)0, int8_t: INT8_MIN, int16_t: INT16_MIN, int32_t: INT32_MIN, default: 0))
#define TYPE_HI(T)                                                                           \
    ((int64_t)_Generic((T)0, uint8_t: UINT8_MAX, uint16_t: UINT16_MAX, uint32_t: UINT32_MAX, \
                       int8_t: INT8_MAX, int16_t: INT16_MAX, int32_t: INT32_MAX))
#define ENTRY(m, s, T, lo, hi) {#m "." #s, enc_##m##_##s, dec_##m##_##s, rng_##m##_##s, lo, hi, TYPE_LO(T), TYPE_HI(T)},
static const signal_case kSignals[] = {ALL(ENTRY)};
#define N_SIGNALS (sizeof kSignals / sizeof kSignals[0])

static uint64_t rng_state = 0x9E3779B97F4A7C15u;
static double uniform(double lo, double hi)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return lo + (hi - lo) * ((double)(rng_state >> 11) / 9007199254740992.0);
}

static void test_half_lsb_round_trip(void **s)
{
    (void)s;
    assert_int_equal(N_SIGNALS, 14u + 9u + 9u + 17u + 12u + 21u + 8u + 12u + 11u + 10u);
    for (size_t k = 0; k < N_SIGNALS; ++k) {
        const signal_case *c = &kSignals[k];
        const double lsb = c->dec(1) - c->dec(0);
        assert_true(lsb > 0.0);
        for (int n = 0; n < 2000; ++n) {
            const double v = n == 0 ? c->lo : n == 1 ? c->hi : uniform(c->lo, c->hi);
            const int64_t raw = c->enc(v);
            if (!c->in_range(raw)) {
                fail_msg("%s: %.17g encodes to %lld, out of its own range", c->name, v, (long long)raw);
            }
            const double back = c->dec(raw);
            if (!(fabs(back - v) <= 0.5 * lsb)) {
                fail_msg("%s: %.17g -> %lld -> %.17g, off by %.3g LSB", c->name, v, (long long)raw, back,
                         fabs(back - v) / lsb);
            }
        }
    }
}

static void test_range_ends(void **s)
{
    (void)s;
    size_t narrower = 0;
    for (size_t k = 0; k < N_SIGNALS; ++k) {
        const signal_case *c = &kSignals[k];
        const int64_t lo = c->enc(c->lo), hi = c->enc(c->hi);
        assert_true(c->in_range(lo));
        assert_true(c->in_range(hi));
        if (lo > c->type_lo) {
            if (c->in_range(lo - 1)) {
                fail_msg("%s: raw %lld below the minimum accepted", c->name, (long long)(lo - 1));
            }
            ++narrower;
        }
        if (hi < c->type_hi) {
            if (c->in_range(hi + 1)) {
                fail_msg("%s: raw %lld above the maximum accepted", c->name, (long long)(hi + 1));
            }
            ++narrower;
        }
    }
    /* Every setpoint and wrench value, and the enumerations, have a range to enforce. */
    assert_true(narrower >= 2u * (12u + 9u));
}

/* Fills a message struct with random in-range raw values through the encoders. */
#define FILL(m, sg, T, lo, hi) msg->sg = pm3r_can_##m##_##sg##_encode(uniform(lo, hi));
static void fill_setpoint(struct pm3r_can_setpoint_t *msg) { SETPOINT(FILL) }
static void fill_wrench(struct pm3r_can_wrench_t *msg) { WRENCH(FILL) }
static void fill_command(struct pm3r_can_command_1_t *msg) { COMMAND(FILL) }
static void fill_status(struct pm3r_can_status_1_t *msg) { STATUS(FILL) }
static void fill_decomp(struct pm3r_can_decomp_1_t *msg) { DECOMP(FILL) }
static void fill_heartbeat(struct pm3r_can_heartbeat_1_t *msg) { HEARTBEAT(FILL) }
static void fill_fault(struct pm3r_can_fault_1_t *msg) { FAULT(FILL) }
static void fill_servo(struct pm3r_can_servo_1_t *msg) { SERVO(FILL) }
static void fill_setpoint_compact(struct pm3r_can_setpoint_compact_t *msg) { SETPOINT_COMPACT(FILL) }
static void fill_compact(struct pm3r_can_compact_1_t *msg) { COMPACT(FILL) }

/* pack -> unpack gives the struct back; a buffer one byte short is refused. */
#define ROUND_TRIP(m, fill, len)                                                             \
    do {                                                                                     \
        struct pm3r_can_##m##_t a, b;                                                        \
        memset(&a, 0, sizeof a);                                                             \
        memset(&b, 0, sizeof b);                                                             \
        fill(&a);                                                                            \
        uint8_t buf[64];                                                                     \
        assert_int_equal(pm3r_can_##m##_pack(buf, &a, sizeof buf), (int)(len));              \
        assert_int_equal(pm3r_can_##m##_unpack(&b, buf, (len)), 0);                          \
        assert_memory_equal(&a, &b, sizeof a);                                               \
        assert_true(pm3r_can_##m##_pack(buf, &a, (len) - 1u) < 0);                           \
        assert_true(pm3r_can_##m##_unpack(&b, buf, (len) - 1u) < 0);                         \
    } while (0)

static void test_pack_unpack(void **s)
{
    (void)s;
    for (int n = 0; n < 500; ++n) {
        ROUND_TRIP(setpoint, fill_setpoint, PM3R_CAN_SETPOINT_LENGTH);
        ROUND_TRIP(wrench, fill_wrench, PM3R_CAN_WRENCH_LENGTH);
        ROUND_TRIP(command_1, fill_command, PM3R_CAN_COMMAND_1_LENGTH);
        ROUND_TRIP(status_1, fill_status, PM3R_CAN_STATUS_1_LENGTH);
        ROUND_TRIP(decomp_1, fill_decomp, PM3R_CAN_DECOMP_1_LENGTH);
        ROUND_TRIP(heartbeat_1, fill_heartbeat, PM3R_CAN_HEARTBEAT_1_LENGTH);
        ROUND_TRIP(fault_1, fill_fault, PM3R_CAN_FAULT_1_LENGTH);
        ROUND_TRIP(servo_1, fill_servo, PM3R_CAN_SERVO_1_LENGTH);
        ROUND_TRIP(setpoint_compact, fill_setpoint_compact, PM3R_CAN_SETPOINT_COMPACT_LENGTH);
        ROUND_TRIP(compact_1, fill_compact, PM3R_CAN_COMPACT_1_LENGTH);
    }
}

/* One copy per message family: the node-1 functions serve every node (the generator refuses a
 * DBC whose per-node layouts differ; tests/python/test_protocol_c_roundtrip.py decodes node 2's
 * and 3's frames as cantools encodes them with these functions). Only the IDs differ. */
static void test_node_ids_are_base_plus_node(void **s)
{
    (void)s;
    /* IDs: base + node, as the application computes them. */
    assert_int_equal(PM3R_CAN_SETPOINT_FRAME_ID, PM3R_DRIVE_ID_SETPOINT);
    assert_int_equal(PM3R_CAN_WRENCH_FRAME_ID, PM3R_DRIVE_ID_WRENCH);
    assert_int_equal(PM3R_CAN_SETPOINT_COMPACT_FRAME_ID, PM3R_DRIVE_ID_SETPOINT_COMPACT);
    const uint32_t ids[7][3] = {
        {PM3R_CAN_FAULT_1_FRAME_ID, PM3R_CAN_FAULT_2_FRAME_ID, PM3R_CAN_FAULT_3_FRAME_ID},
        {PM3R_CAN_COMMAND_1_FRAME_ID, PM3R_CAN_COMMAND_2_FRAME_ID, PM3R_CAN_COMMAND_3_FRAME_ID},
        {PM3R_CAN_STATUS_1_FRAME_ID, PM3R_CAN_STATUS_2_FRAME_ID, PM3R_CAN_STATUS_3_FRAME_ID},
        {PM3R_CAN_DECOMP_1_FRAME_ID, PM3R_CAN_DECOMP_2_FRAME_ID, PM3R_CAN_DECOMP_3_FRAME_ID},
        {PM3R_CAN_HEARTBEAT_1_FRAME_ID, PM3R_CAN_HEARTBEAT_2_FRAME_ID, PM3R_CAN_HEARTBEAT_3_FRAME_ID},
        {PM3R_CAN_SERVO_1_FRAME_ID, PM3R_CAN_SERVO_2_FRAME_ID, PM3R_CAN_SERVO_3_FRAME_ID},
        {PM3R_CAN_COMPACT_1_FRAME_ID, PM3R_CAN_COMPACT_2_FRAME_ID, PM3R_CAN_COMPACT_3_FRAME_ID}};
    const uint32_t bases[7] = {PM3R_DRIVE_ID_FAULT, PM3R_DRIVE_ID_COMMAND, PM3R_DRIVE_ID_STATUS,
                               PM3R_DRIVE_ID_DECOMP, PM3R_DRIVE_ID_HEARTBEAT, PM3R_DRIVE_ID_SERVO,
                               PM3R_DRIVE_ID_COMPACT};
    for (int f = 0; f < 7; ++f) {
        for (unsigned n = 1; n <= 3; ++n) {
            assert_int_equal(ids[f][n - 1], bases[f] + n);
        }
    }
    /* Every frame is CAN FD with a standard ID (the generator checks the DBC says so too). */
    assert_int_equal(PM3R_CAN_SETPOINT_IS_EXTENDED, 0);
    assert_int_equal(PM3R_CAN_STATUS_1_IS_EXTENDED, 0);
}

/* pm3r_wire.h's fraction bits are the DBC's scales, exactly. */
static void test_wire_scales_are_the_dbc(void **s)
{
    (void)s;
    const struct {
        const char *what;
        double scale;
        int fb;
    } k[] = {
        {"phi", pm3r_can_setpoint_phi_x_decode(1), PM3R_WIRE_FB_PHI},
        {"dphi", pm3r_can_setpoint_dphi_y_decode(1), PM3R_WIRE_FB_DPHI},
        {"ddphi", pm3r_can_setpoint_ddphi_z_decode(1), PM3R_WIRE_FB_DDPHI},
        {"dddphi", pm3r_can_setpoint_dddphi_x_decode(1), PM3R_WIRE_FB_DDDPHI},
        {"force", pm3r_can_wrench_force_x_decode(1), PM3R_WIRE_FB_FORCE},
        {"point", pm3r_can_wrench_point_y_decode(1), PM3R_WIRE_FB_POINT},
        {"moment", pm3r_can_wrench_moment_z_decode(1), PM3R_WIRE_FB_MOMENT},
        {"q", pm3r_can_status_1_q_decode(1), PM3R_WIRE_FB_Q},
        {"qd", pm3r_can_status_1_qd_decode(1), PM3R_WIRE_FB_QD},
        {"qdd", pm3r_can_status_1_qdd_decode(1), PM3R_WIRE_FB_QDD},
        {"tau", pm3r_can_status_1_tau_decode(1), PM3R_WIRE_FB_TAU},
        {"tau_cmd", pm3r_can_status_1_tau_cmd_decode(1), PM3R_WIRE_FB_TAU},
        {"tau_rotor", pm3r_can_decomp_1_tau_rotor_decode(1), PM3R_WIRE_FB_TAU},
        {"power", pm3r_can_status_1_power_decode(1), PM3R_WIRE_FB_POWER},
        {"theta_cmd", pm3r_can_status_1_theta_cmd_decode(1), PM3R_WIRE_FB_THETA},
        {"omega_cmd", pm3r_can_status_1_omega_cmd_decode(1), PM3R_WIRE_FB_OMEGA},
        {"servo following_error", pm3r_can_servo_1_following_error_decode(1), PM3R_WIRE_FB_FOLLOWING},
        {"compact phi", pm3r_can_setpoint_compact_phi_x_decode(1), PM3R_WIRE_FB_C_PHI},
        {"compact dphi", pm3r_can_setpoint_compact_dphi_y_decode(1), PM3R_WIRE_FB_C_DPHI},
        {"compact ddphi", pm3r_can_setpoint_compact_ddphi_z_decode(1), PM3R_WIRE_FB_C_DDPHI},
        {"compact tau", pm3r_can_compact_1_tau_decode(1), PM3R_WIRE_FB_C_TAU},
        {"compact theta_cmd", pm3r_can_compact_1_theta_cmd_decode(1), PM3R_WIRE_FB_THETA},
        {"compact omega_cmd", pm3r_can_compact_1_omega_cmd_decode(1), PM3R_WIRE_FB_C_OMEGA},
        {"compact following_error", pm3r_can_compact_1_following_error_decode(1),
         PM3R_WIRE_FB_C_FOLLOWING},
    };
    for (size_t i = 0; i < sizeof k / sizeof k[0]; ++i) {
        if (k[i].scale != ldexp(1.0, -k[i].fb)) {
            fail_msg("%s: DBC scale %.17g, pm3r_wire.h 2^-%d", k[i].what, k[i].scale, k[i].fb);
        }
        assert_true((double)pm3r_wire_pow2f_neg(k[i].fb) == k[i].scale);
    }
}

/* The drive's float -> wire conversion: within half an LSB, clamped with a flag outside int32,
 * NaN flagged. Torque at 2^-27 N*m holds +-16 N*m. */
static void test_drive_conversions(void **s)
{
    (void)s;
    for (int n = 0; n < 20000; ++n) {
        const float x = (float)uniform(-15.9, 15.9);
        uint8_t sat = 0u;
        const int32_t raw = pm3r_wire_from_float(x, PM3R_WIRE_FB_TAU, &sat);
        assert_int_equal(sat, 0u);
        assert_true(fabs(ldexp((double)raw, -PM3R_WIRE_FB_TAU) - (double)x) <= ldexp(0.5, -PM3R_WIRE_FB_TAU));
        /* And back to float: the nearest float to the raw value (one rounding). */
        const float y = pm3r_wire_to_float(raw, PM3R_WIRE_FB_TAU);
        assert_true(y == (float)ldexp((double)raw, -PM3R_WIRE_FB_TAU));
    }
    uint8_t sat = 0u;
    assert_int_equal(pm3r_wire_from_float(16.0f, PM3R_WIRE_FB_TAU, &sat), INT32_MAX);
    assert_int_equal(sat, 1u);
    sat = 0u;
    assert_int_equal(pm3r_wire_from_float(-16.0f, PM3R_WIRE_FB_TAU, &sat), INT32_MIN); /* exactly -2^31 */
    assert_int_equal(sat, 0u);
    assert_int_equal(pm3r_wire_from_float(-16.5f, PM3R_WIRE_FB_TAU, &sat), INT32_MIN);
    assert_int_equal(sat, 1u);
    sat = 0u;
    assert_int_equal(pm3r_wire_from_float(INFINITY, PM3R_WIRE_FB_TAU, &sat), INT32_MAX);
    assert_int_equal(sat, 1u);
    sat = 0u;
    assert_int_equal(pm3r_wire_from_float(NAN, PM3R_WIRE_FB_TAU, &sat), 0);
    assert_int_equal(sat, 1u);
    /* Ties to even at the LSB: 2.5 and 3.5 LSB. */
    sat = 0u;
    assert_int_equal(pm3r_wire_from_float(2.5f, 0, &sat), 2);
    assert_int_equal(pm3r_wire_from_float(3.5f, 0, &sat), 4);
    assert_int_equal(pm3r_wire_from_float(-2.5f, 0, &sat), -2);
    assert_int_equal(sat, 0u);
    /* The inline rounding against libm's lrintf (default mode, ties to even): every half
     * integer and its neighbours around 0, 2^22, 2^23 and 2^24 either side, where float's LSB
     * changes, and random values over the whole range. */
    const float around[] = {0.0f, 4194304.0f, 8388608.0f, 16777216.0f};
    for (size_t a = 0; a < sizeof around / sizeof around[0]; ++a) {
        for (int sign = -1; sign <= 1; sign += 2) {
            float x = (float)sign * around[a];
            for (int n = 0; n < 64; ++n) {
                x = nextafterf(x, -INFINITY);
            }
            for (int n = 0; n < 128; ++n, x = nextafterf(x, INFINITY)) {
                const float cases[] = {x, x + 0.5f, x - 0.5f};
                for (size_t c = 0; c < 3; ++c) {
                    assert_int_equal(pm3r_wire_round_f(cases[c]), (int32_t)lrintf(cases[c]));
                }
            }
        }
    }
    for (int n = 0; n < 20000; ++n) {
        const float x = (float)uniform(-2147483520.0, 2147483520.0) * (float)ldexp(1.0, -(n % 31));
        assert_int_equal(pm3r_wire_round_f(x), (int32_t)lrintf(x));
    }

    /* Wire -> Q (right shift by 2, rounding to nearest, ties up): 5/4 = 1.25 -> 1,
     * 6/4 = 1.5 -> 2, -6/4 = -1.5 -> -1, -7/4 = -1.75 -> -2. */
    assert_int_equal(pm3r_wire_to_q(5, 31, 29), 1);
    assert_int_equal(pm3r_wire_to_q(6, 31, 29), 2);
    assert_int_equal(pm3r_wire_to_q(-6, 31, 29), -1);
    assert_int_equal(pm3r_wire_to_q(-7, 31, 29), -2);
    assert_int_equal(pm3r_wire_to_q(INT32_MAX, 31, 29), 536870912);   /* (2^31 - 1)/4 rounds to 2^29 */
    assert_int_equal(pm3r_wire_to_q(INT32_MIN, 31, 29), -536870912);
    assert_int_equal(pm3r_wire_to_q(-12345, 27, 27), -12345);
    /* Q -> wire (left shift), clamped: Q10.21 torque to 2^-27: x64. */
    sat = 0u;
    assert_int_equal(pm3r_wire_from_q(1000, 21, 27, &sat), 64000);
    assert_int_equal(pm3r_wire_from_q(-1000, 21, 27, &sat), -64000);
    assert_int_equal(sat, 0u);
    assert_int_equal(pm3r_wire_from_q(1 << 25, 21, 27, &sat), INT32_MAX); /* 16 N*m */
    assert_int_equal(sat, 1u);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_half_lsb_round_trip),
               cmocka_unit_test(test_range_ends),
               cmocka_unit_test(test_pack_unpack),
               cmocka_unit_test(test_node_ids_are_base_plus_node),
               cmocka_unit_test(test_wire_scales_are_the_dbc),
               cmocka_unit_test(test_drive_conversions))
