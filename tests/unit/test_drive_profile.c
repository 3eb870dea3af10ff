/* test_drive_profile.c: the answer profiles (SET_MODE profile) and SetpointCompact, for both
 * variants. VERIFICATION (the default) answers each setpoint with Status; COMPACT with the
 * Compact frame, whose fields must be the full Status's of a second drive fed the same frames
 * in VERIFICATION, narrowed as pm3r.dbc says (tau and omega_cmd rounded to nearest into their
 * fields, theta_cmd's low 24 bits), and REQUEST_STATUS turns the next answer into the full
 * Status. SetpointCompact must give the very knots and Status that the Setpoint of its decoded
 * values gives (seq and time unwrapped, dddphi the difference quotient of ddphi, each derived
 * here by hand from the DBC's rules); its frame checks refuse a wrong length, a value out of
 * range and a time not after the newest, and change nothing else. In a group of three,
 * Compact frames keep the group stop's silence watch satisfied, and a killed peer still
 * stops the others. */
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

#define NODE 1u
#define STEP_US 400u /* 2.5 kHz, the rate the compact profile is for */

static pm3r_drive drive[2];
static fake_port port[2];
static fake_group group;

static const pm3r_drive_variant kVariants[2] = {PM3R_DRIVE_F32, PM3R_DRIVE_Q31};

static void command_frame(pm3r_can_frame *f, unsigned node, unsigned command, unsigned profile,
                          unsigned token)
{
    struct pm3r_can_command_1_t c;
    memset(&c, 0, sizeof c);
    c.command = (uint8_t)command;
    c.output_mode = (uint8_t)PM3R_DRIVE_MODE_FEEDFORWARD;
    c.profile = (uint8_t)profile;
    c.token = (uint8_t)token;
    memset(f, 0, sizeof *f);
    f->id = PM3R_CAN_COMMAND_1_FRAME_ID - 1u + node;
    f->len = PM3R_CAN_COMMAND_1_LENGTH;
    f->flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
    (void)pm3r_can_command_1_pack(f->data, &c, sizeof f->data);
}

/* The newest heartbeat of node 1 on p (the acknowledgement of the last command). */
static struct pm3r_can_heartbeat_1_t last_heartbeat(const fake_port *p)
{
    const size_t n = fake_port_count_id(p, PM3R_CAN_HEARTBEAT_1_FRAME_ID);
    assert_true(n > 0u);
    const pm3r_can_frame *f = fake_port_find_id(p, PM3R_CAN_HEARTBEAT_1_FRAME_ID, n - 1u);
    struct pm3r_can_heartbeat_1_t hb;
    assert_int_equal(pm3r_can_heartbeat_1_unpack(&hb, f->data, f->len), 0);
    return hb;
}

static void set_profile(pm3r_drive *d, fake_port *p, unsigned profile, unsigned want_result)
{
    pm3r_can_frame f;
    command_frame(&f, NODE, PM3R_DRIVE_CMD_SET_MODE, profile, 9u);
    fake_send_frame(d, p, &f);
    const struct pm3r_can_heartbeat_1_t hb = last_heartbeat(p);
    assert_int_equal(hb.last_command, PM3R_DRIVE_CMD_SET_MODE);
    assert_int_equal(hb.last_result, want_result);
}

/* The coning setpoint at t as a full Setpoint, each value at its LSB. */
static void coning_setpoint(pm3r_can_frame *f, uint16_t seq, uint32_t t_us)
{
    double v[4][3];
    fake_coning(1e-6 * (double)t_us, v);
    int32_t raw[4][3];
    const int fb[4] = {PM3R_WIRE_FB_PHI, PM3R_WIRE_FB_DPHI, PM3R_WIRE_FB_DDPHI, PM3R_WIRE_FB_DDDPHI};
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            assert_int_equal(fake_to_raw(v[q][i], fb[q], &raw[q][i]), 0);
        }
    }
    fake_setpoint_raw(f, seq, t_us, raw);
}

/* A SetpointCompact frame of raw values (its own units: phi 2^-23 rad, dphi 2^-11 rad/s,
 * ddphi 2^-7 rad/s^2); seq and time cut to their low 8 and 16 bits. */
static void compact_frame(pm3r_can_frame *f, unsigned seq, uint32_t t_us, const int32_t c[3][3])
{
    struct pm3r_can_setpoint_compact_t s;
    memset(&s, 0, sizeof s);
    s.seq = (uint8_t)(seq & 0xFFu);
    s.time_us = (uint16_t)(t_us & 0xFFFFu);
    s.phi_x = c[0][0];
    s.phi_y = c[0][1];
    s.phi_z = c[0][2];
    s.dphi_x = (int16_t)c[1][0];
    s.dphi_y = (int16_t)c[1][1];
    s.dphi_z = (int16_t)c[1][2];
    s.ddphi_x = (int16_t)c[2][0];
    s.ddphi_y = (int16_t)c[2][1];
    s.ddphi_z = (int16_t)c[2][2];
    memset(f, 0, sizeof *f);
    f->id = PM3R_CAN_SETPOINT_COMPACT_FRAME_ID;
    f->len = PM3R_CAN_SETPOINT_COMPACT_LENGTH;
    f->flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
    (void)pm3r_can_setpoint_compact_pack(f->data, &s, sizeof f->data);
}

/* The coning values at t rounded to SetpointCompact's LSBs. */
static void coning_compact_raw(uint32_t t_us, int32_t c[3][3])
{
    double v[4][3];
    fake_coning(1e-6 * (double)t_us, v);
    const int fb[3] = {23, 11, 7};
    for (int q = 0; q < 3; ++q) {
        for (int i = 0; i < 3; ++i) {
            assert_int_equal(fake_to_raw(v[q][i], fb[q], &c[q][i]), 0);
        }
    }
}

static void coning_compact(pm3r_can_frame *f, unsigned seq, uint32_t t_us)
{
    int32_t c[3][3];
    coning_compact_raw(t_us, c);
    compact_frame(f, seq, t_us, c);
}

/* The Setpoint a SetpointCompact of values c stands for, by the DBC's rules: phi x 2^8, dphi
 * and ddphi x 2^16 in Setpoint's units; dddphi the difference quotient of ddphi from the
 * previous setpoint's (prev, h_us before; none for the first: 0), in 2^-17 rad/s^3 rounded to
 * nearest, clamped to the default machine's +-1e4 rad/s^3. */
static void decoded_setpoint(pm3r_can_frame *f, uint16_t seq, uint32_t t_us, const int32_t c[3][3],
                             const int32_t (*prev)[3], uint32_t h_us)
{
    int32_t raw[4][3];
    for (int i = 0; i < 3; ++i) {
        raw[0][i] = c[0][i] * 256;
        raw[1][i] = c[1][i] * 65536;
        raw[2][i] = c[2][i] * 65536;
        raw[3][i] = 0;
        if (prev != NULL) {
            /* d 2^-7 rad/s^2 over h us = d 2^10 10^6 / h in 2^-17 rad/s^3 (the product exact,
             * the quotient rounded once, well clear of a tie's rounding). */
            const double jerk = ldexp((double)(c[2][i] - prev[2][i]), 10) * 1e6 / (double)h_us;
            raw[3][i] = (int32_t)fmax(-1e4 * 131072.0, fmin(1e4 * 131072.0, round(jerk)));
        }
    }
    fake_setpoint_raw(f, seq, t_us, raw);
}

/* Two Status frames equal but for compute_ns (bytes 40..43: the port clock's reading). */
static void assert_same_status(const pm3r_can_frame *a, const pm3r_can_frame *b)
{
    assert_int_equal(a->len, PM3R_CAN_STATUS_1_LENGTH);
    assert_int_equal(b->len, PM3R_CAN_STATUS_1_LENGTH);
    assert_memory_equal(a->data, b->data, 40u);
    assert_memory_equal(a->data + 44, b->data + 44, PM3R_CAN_STATUS_1_LENGTH - 44u);
}

static void enabled(pm3r_drive *d, fake_port *p, pm3r_drive_variant v, unsigned profile)
{
    assert_int_equal(fake_drive_init(d, p, NODE, v, PM3R_DRIVE_LOCKSTEP), 0);
    if (profile != PM3R_DRIVE_PROFILE_VERIFICATION) {
        set_profile(d, p, profile, PM3R_DRIVE_RESULT_OK);
    }
    fake_send_command(d, p, PM3R_DRIVE_CMD_ENABLE, 1u);
    assert_int_equal(d->state, PM3R_DRIVE_ENABLED);
    fake_port_clear_tx(p);
}

static void test_default_is_verification(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        assert_int_equal(fake_drive_init(&drive[0], &port[0], NODE, kVariants[v], PM3R_DRIVE_LOCKSTEP), 0);
        fake_send_command(&drive[0], &port[0], PM3R_DRIVE_CMD_PING, 2u);
        assert_int_equal(last_heartbeat(&port[0]).profile, PM3R_DRIVE_PROFILE_VERIFICATION);
        fake_send_command(&drive[0], &port[0], PM3R_DRIVE_CMD_ENABLE, 1u);
        fake_port_clear_tx(&port[0]);
        pm3r_can_frame f;
        coning_setpoint(&f, 0u, 0u);
        fake_send_frame(&drive[0], &port[0], &f);
        assert_int_equal(fake_port_count_id(&port[0], PM3R_CAN_STATUS_1_FRAME_ID), 1u);
        assert_int_equal(fake_port_count_id(&port[0], PM3R_CAN_COMPACT_1_FRAME_ID), 0u);
    }
}

static void test_set_mode_profile(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        assert_int_equal(fake_drive_init(&drive[0], &port[0], NODE, kVariants[v], PM3R_DRIVE_LOCKSTEP), 0);
        set_profile(&drive[0], &port[0], PM3R_DRIVE_PROFILE_COMPACT, PM3R_DRIVE_RESULT_OK);
        assert_int_equal(last_heartbeat(&port[0]).profile, PM3R_DRIVE_PROFILE_COMPACT);
        /* Out of its range (0..1): INVALID, counted, the profile unchanged. */
        const uint32_t bad = drive[0].cnt.bad_range;
        set_profile(&drive[0], &port[0], 2u, PM3R_DRIVE_RESULT_INVALID);
        assert_int_equal(drive[0].cnt.bad_range, bad + 1u);
        assert_int_equal(drive[0].profile, PM3R_DRIVE_PROFILE_COMPACT);
        /* Back to VERIFICATION, then ENABLED: SET_MODE refused, the profile unchanged. */
        set_profile(&drive[0], &port[0], PM3R_DRIVE_PROFILE_VERIFICATION, PM3R_DRIVE_RESULT_OK);
        fake_send_command(&drive[0], &port[0], PM3R_DRIVE_CMD_ENABLE, 1u);
        set_profile(&drive[0], &port[0], PM3R_DRIVE_PROFILE_COMPACT, PM3R_DRIVE_RESULT_REFUSED_STATE);
        assert_int_equal(last_heartbeat(&port[0]).profile, PM3R_DRIVE_PROFILE_VERIFICATION);
        /* REQUEST_STATUS: ENABLED only. */
        fake_send_command(&drive[0], &port[0], PM3R_DRIVE_CMD_REQUEST_STATUS, 3u);
        assert_int_equal(last_heartbeat(&port[0]).last_result, PM3R_DRIVE_RESULT_OK);
        fake_send_command(&drive[0], &port[0], PM3R_DRIVE_CMD_DISABLE, 4u);
        const uint32_t refused = drive[0].cnt.refused;
        fake_send_command(&drive[0], &port[0], PM3R_DRIVE_CMD_REQUEST_STATUS, 5u);
        assert_int_equal(last_heartbeat(&port[0]).last_result, PM3R_DRIVE_RESULT_REFUSED_STATE);
        assert_int_equal(drive[0].cnt.refused, refused + 1u);
    }
}

/* round(x / 2^sh), halves up, by hand. */
static int64_t narrowed(int32_t x, int sh)
{
    return (int64_t)floor(ldexp((double)x, -sh) + 0.5);
}

/* Drive 0 in COMPACT, drive 1 in VERIFICATION, the same setpoints: every Compact frame holds
 * the full Status's values narrowed as pm3r.dbc says, and its seq the low 8 bits of the
 * setpoint's. */
static void test_compact_carries_the_status(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        enabled(&drive[0], &port[0], kVariants[v], PM3R_DRIVE_PROFILE_COMPACT);
        enabled(&drive[1], &port[1], kVariants[v], PM3R_DRIVE_PROFILE_VERIFICATION);
        const unsigned n = 300u; /* past 255: the seq wraps in the Compact frame */
        for (unsigned k = 0; k < n; ++k) {
            pm3r_can_frame f;
            /* seq 7 skipped: a gap, flagged in the next answer of both */
            const uint16_t seq = (uint16_t)(k < 7u ? k : k + 1u);
            coning_setpoint(&f, seq, k * STEP_US);
            fake_send_frame(&drive[0], &port[0], &f);
            fake_send_frame(&drive[1], &port[1], &f);
        }
        assert_int_equal(fake_port_count_id(&port[0], PM3R_CAN_STATUS_1_FRAME_ID), 0u);
        assert_int_equal(fake_port_count_id(&port[0], PM3R_CAN_COMPACT_1_FRAME_ID), n);
        assert_int_equal(fake_port_count_id(&port[1], PM3R_CAN_STATUS_1_FRAME_ID), n);
        unsigned gaps = 0u;
        int32_t tau_max = 0;
        int32_t omega_max = 0;
        for (unsigned k = 0; k < n; ++k) {
            const pm3r_can_frame *fc = fake_port_find_id(&port[0], PM3R_CAN_COMPACT_1_FRAME_ID, k);
            const pm3r_can_frame *fs = fake_port_find_id(&port[1], PM3R_CAN_STATUS_1_FRAME_ID, k);
            assert_int_equal(fc->len, PM3R_CAN_COMPACT_1_LENGTH);
            struct pm3r_can_compact_1_t c;
            struct pm3r_can_status_1_t st;
            assert_int_equal(pm3r_can_compact_1_unpack(&c, fc->data, fc->len), 0);
            assert_int_equal(pm3r_can_status_1_unpack(&st, fs->data, fs->len), 0);
            assert_int_equal(c.seq, st.seq & 0xFFu);
            assert_int_equal(c.state, st.state);
            assert_int_equal(c.fault, st.fault);
            assert_int_equal(c.flag_saturated, st.flag_saturated);
            assert_int_equal(c.flag_seq_gap, st.flag_seq_gap);
            assert_int_equal(c.flag_underrun, st.flag_underrun);
            /* tau 2^-27 -> 2^-19 N*m, omega 2^-17 -> 2^-7 rad/s, theta's low 24 bits. */
            assert_int_equal(c.tau, narrowed(st.tau, 8));
            assert_int_equal(c.omega_cmd, narrowed(st.omega_cmd, 10));
            const int64_t wrapped = (((int64_t)st.theta_cmd + (1 << 23)) & 0xFFFFFF) - (1 << 23);
            assert_int_equal(c.theta_cmd, wrapped);
            assert_int_equal(c.following_error, 0); /* open loop */
            gaps += c.flag_seq_gap;
            tau_max = st.tau > tau_max ? st.tau : tau_max;
            omega_max = st.omega_cmd > omega_max ? st.omega_cmd : omega_max;
        }
        /* Not a vacuous comparison: the drive streamed, with torque and speed many compact
         * LSBs large, and saw the gap once. */
        assert_int_equal(gaps, 1u);
        assert_true(tau_max > 100 * 256);
        assert_true(omega_max > 100 * 1024);
        assert_int_equal(drive[0].state, PM3R_DRIVE_ENABLED);
    }
}

/* REQUEST_STATUS: the next answer, and only that one, is the full Status, equal to the
 * VERIFICATION drive's. */
static void test_request_status(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        enabled(&drive[0], &port[0], kVariants[v], PM3R_DRIVE_PROFILE_COMPACT);
        enabled(&drive[1], &port[1], kVariants[v], PM3R_DRIVE_PROFILE_VERIFICATION);
        for (unsigned k = 0; k < 6u; ++k) {
            if (k == 3u) {
                fake_send_command(&drive[0], &port[0], PM3R_DRIVE_CMD_REQUEST_STATUS, 7u);
            }
            pm3r_can_frame f;
            coning_setpoint(&f, (uint16_t)k, k * STEP_US);
            fake_send_frame(&drive[0], &port[0], &f);
            fake_send_frame(&drive[1], &port[1], &f);
        }
        assert_int_equal(fake_port_count_id(&port[0], PM3R_CAN_STATUS_1_FRAME_ID), 1u);
        assert_int_equal(fake_port_count_id(&port[0], PM3R_CAN_COMPACT_1_FRAME_ID), 5u);
        struct pm3r_can_status_1_t a;
        const pm3r_can_frame *fa = fake_port_find_id(&port[0], PM3R_CAN_STATUS_1_FRAME_ID, 0u);
        const pm3r_can_frame *fb = fake_port_find_id(&port[1], PM3R_CAN_STATUS_1_FRAME_ID, 3u);
        assert_int_equal(pm3r_can_status_1_unpack(&a, fa->data, fa->len), 0);
        assert_int_equal(a.seq, 3u);
        assert_same_status(fa, fb);
    }
}

static void assert_same_knot(const pm3r_drive_knot *a, const pm3r_drive_knot *b)
{
    assert_int_equal(a->t_us, b->t_us);
    assert_int_equal(a->seq, b->seq);
    assert_memory_equal(a->raw, b->raw, sizeof a->raw);
}

static const pm3r_drive_knot *newest_knot(const pm3r_drive *d)
{
    assert_true(d->knot_count > 0u);
    return &d->knot[(d->knot_first + d->knot_count - 1u) % PM3R_DRIVE_KNOTS];
}

/* SetpointCompact gives the knots and Status that the Setpoint of its decoded values (by hand,
 * decoded_setpoint) gives: 300 setpoints at 2.5 kHz, past the 8-bit seq's and the 16-bit
 * time's wrap (65.536 ms), with a gap of one seq. */
static void test_setpoint_compact(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        enabled(&drive[0], &port[0], kVariants[v], PM3R_DRIVE_PROFILE_VERIFICATION);
        enabled(&drive[1], &port[1], kVariants[v], PM3R_DRIVE_PROFILE_VERIFICATION);
        const unsigned n = 300u;
        int32_t prev[3][3];
        int32_t jerk_max = 0;
        for (unsigned k = 0; k < n; ++k) {
            const uint16_t seq = (uint16_t)(k < 100u ? k : k + 1u);
            const uint32_t t = k * STEP_US;
            int32_t c[3][3];
            coning_compact_raw(t, c);
            pm3r_can_frame f, g;
            compact_frame(&f, seq, t, c);
            decoded_setpoint(&g, seq, t, c, k > 0u ? prev : NULL, STEP_US);
            memcpy(prev, c, sizeof prev);
            fake_send_frame(&drive[0], &port[0], &f);
            fake_send_frame(&drive[1], &port[1], &g);
            assert_same_knot(newest_knot(&drive[0]), newest_knot(&drive[1]));
            for (int i = 0; i < 3; ++i) {
                const int32_t j = newest_knot(&drive[0])->raw[PM3R_DRIVE_DDDPHI][i];
                jerk_max = j > jerk_max ? j : j < -jerk_max ? -j : jerk_max;
            }
        }
        assert_int_equal(newest_knot(&drive[0])->t_us, (n - 1u) * STEP_US);
        assert_int_equal(newest_knot(&drive[0])->seq, n);
        /* The quotient moved: one ddphi LSB in 400 us is 2^10 10^6 / 400 = 2621440. */
        assert_true(jerk_max >= 2621440);
        assert_int_equal(drive[0].cnt.setpoints, n);
        assert_int_equal(drive[0].cnt.seq_gap, 1u);
        assert_int_equal(fake_port_count_id(&port[0], PM3R_CAN_STATUS_1_FRAME_ID), n);
        for (unsigned k = 0; k < n; ++k) {
            assert_same_status(fake_port_find_id(&port[0], PM3R_CAN_STATUS_1_FRAME_ID, k),
                               fake_port_find_id(&port[1], PM3R_CAN_STATUS_1_FRAME_ID, k));
        }
    }
}

/* A frame that must be refused: counted in *counter, nothing else changes (the drive's state
 * bytes but that counter, and no frame out). */
static void assert_refused(pm3r_drive *d, fake_port *p, const pm3r_can_frame *f, uint32_t *counter)
{
    static pm3r_drive before;
    memcpy(&before, d, sizeof before);
    const size_t sent = p->tx_count;
    fake_send_frame(d, p, f);
    assert_int_equal(*counter, *(uint32_t *)((char *)&before + ((char *)counter - (char *)d)) + 1u);
    --*counter;
    assert_memory_equal(&before, d, sizeof before);
    ++*counter;
    assert_int_equal(p->tx_count, sent);
}

/* SetpointCompact's checks: exact length, every value in range, the time after the newest
 * (the low bits' difference in -2^15..2^15 - 1 us); the derived dddphi clamped to the
 * machine's limit; the first setpoint of a stream at the time nearest the drive's clock. */
static void test_setpoint_compact_checks(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        enabled(&drive[0], &port[0], kVariants[v], PM3R_DRIVE_PROFILE_VERIFICATION);
        pm3r_drive *d = &drive[0];
        fake_port *p = &port[0];
        d->config.watchdog_us = 40000u; /* room for the longest step the time's 16 bits allow */
        int32_t c[3][3];
        coning_compact_raw(0u, c);
        pm3r_can_frame f;
        compact_frame(&f, 0u, 0u, c);
        fake_send_frame(d, p, &f);
        assert_int_equal(d->cnt.setpoints, 1u);
        /* Lengths: Setpoint's 64, the old 48, one byte short. */
        const uint8_t lengths[3] = {64u, 48u, PM3R_CAN_SETPOINT_COMPACT_LENGTH - 1u};
        for (int i = 0; i < 3; ++i) {
            pm3r_can_frame g;
            compact_frame(&g, 1u, STEP_US, c);
            g.len = lengths[i];
            assert_refused(d, p, &g, &d->cnt.bad_length);
        }
        /* One LSB past each range: phi 0.5 rad (2^22), dphi 10 rad/s (20480), ddphi 200
         * rad/s^2 (25600), on either side. */
        const int32_t ends[3] = {4194304, 20480, 25600};
        for (int q = 0; q < 3; ++q) {
            for (int sign = -1; sign <= 1; sign += 2) {
                int32_t b[3][3];
                memcpy(b, c, sizeof b);
                b[q][1] = sign * (ends[q] + 1);
                pm3r_can_frame g;
                compact_frame(&g, 1u, STEP_US, b);
                assert_refused(d, p, &g, &d->cnt.bad_range);
                b[q][1] = sign * ends[q]; /* at the limit: in range */
                compact_frame(&g, 1u, STEP_US, b);
                struct pm3r_can_setpoint_compact_t u;
                assert_int_equal(pm3r_can_setpoint_compact_unpack(&u, g.data, g.len), 0);
                assert_true(q != 0 || pm3r_can_setpoint_compact_phi_y_is_in_range(u.phi_y));
            }
        }
        /* Time: a repeat, a step back of 1 us, a step of 2^15 us (reads as -2^15) refused. */
        const uint32_t bad_t[3] = {0u, 65535u, 32768u};
        for (int i = 0; i < 3; ++i) {
            pm3r_can_frame g;
            compact_frame(&g, 1u, bad_t[i], c);
            assert_refused(d, p, &g, &d->cnt.refused);
        }
        /* The longest step, 2^15 - 1 us, is taken; then a ddphi step of 2 LSBs (2^-6 rad/s^2)
         * in 1 us, a quotient of 15625 rad/s^3: dddphi clamped to +1e4 rad/s^3 (the default
         * machine's limit, 1e4 2^17). A larger step would be one no trajectory within the
         * limit makes, refused by the step check (pm3r_plausible.h). */
        pm3r_can_frame g;
        compact_frame(&g, 1u, 32767u, c);
        fake_send_frame(d, p, &g);
        assert_int_equal(d->cnt.setpoints, 2u);
        assert_int_equal(newest_knot(d)->t_us, 32767u);
        assert_int_equal(newest_knot(d)->seq, 1u);
        int32_t b[3][3];
        memcpy(b, c, sizeof b);
        for (int i = 0; i < 3; ++i) {
            /* phi moved on by dphi x 1 us (2^-11 rad/s x 1e-6 s = 2^12 1e-6 of 2^-23 rad). */
            b[0][i] = c[0][i] + (int32_t)lround((double)c[1][i] * 4096.0 / 1e6);
        }
        b[2][0] = c[2][0] + 2;
        b[2][1] = c[2][1] - 2;
        compact_frame(&g, 2u, 32768u, b);
        fake_send_frame(d, p, &g);
        assert_int_equal(d->cnt.setpoints, 3u);
        assert_int_equal(newest_knot(d)->raw[PM3R_DRIVE_DDDPHI][0], 1310720000);
        assert_int_equal(newest_knot(d)->raw[PM3R_DRIVE_DDDPHI][1], -1310720000);
        assert_int_equal(newest_knot(d)->raw[PM3R_DRIVE_DDDPHI][2], 0);
        assert_int_equal(newest_knot(d)->t_us, 32768u);
        /* A new stream: its first setpoint takes the time nearest the drive's clock (set to
         * 40000 us here) with its low bits: 20000 -> 20000, 60000 -> 60000, 1000 -> 66536
         * (26536 ahead rather than 39000 behind). */
        const uint16_t low[3] = {20000u, 60000u, 1000u};
        const uint32_t want[3] = {20000u, 60000u, 66536u};
        for (int i = 0; i < 3; ++i) {
            fake_send_command(d, p, PM3R_DRIVE_CMD_DISABLE, 5u);
            fake_send_command(d, p, PM3R_DRIVE_CMD_ENABLE, 6u);
            d->now_us = 40000u;
            compact_frame(&g, 9u, low[i], c);
            fake_send_frame(d, p, &g);
            assert_int_equal(d->knot_count, 1u);
            assert_int_equal(newest_knot(d)->t_us, want[i]);
            assert_int_equal(newest_knot(d)->seq, 9u);
            assert_int_equal(newest_knot(d)->raw[PM3R_DRIVE_DDDPHI][0], 0);
        }
    }
}

/* A group of three in COMPACT: 50 setpoints, far more than the 3 periods of silence the
 * group stop allows, and no PEER fault; then drive 3 killed: the others stop with PEER. */
static void test_group_in_compact(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        assert_int_equal(fake_group_init(&group, kVariants[v], PM3R_DRIVE_LOCKSTEP, 3u), 0);
        for (unsigned node = 1u; node <= 3u; ++node) {
            pm3r_can_frame f;
            command_frame(&f, node, PM3R_DRIVE_CMD_SET_MODE, PM3R_DRIVE_PROFILE_COMPACT, 1u);
            fake_group_send(&group, &f);
        }
        for (unsigned node = 1u; node <= 3u; ++node) {
            fake_group_command(&group, node, PM3R_DRIVE_CMD_ENABLE, 2u);
        }
        for (unsigned node = 0u; node < 3u; ++node) {
            assert_int_equal(group.drive[node].state, PM3R_DRIVE_ENABLED);
            assert_int_equal(group.drive[node].profile, PM3R_DRIVE_PROFILE_COMPACT);
        }
        unsigned k = 0u;
        for (; k < 50u; ++k) {
            pm3r_can_frame f;
            coning_compact(&f, k, k * STEP_US);
            fake_group_send(&group, &f);
        }
        for (unsigned node = 0u; node < 3u; ++node) {
            assert_int_equal(group.drive[node].state, PM3R_DRIVE_ENABLED);
            assert_int_equal(fake_port_count_id(&group.port[node], PM3R_CAN_COMPACT_1_FRAME_ID + node), 50u);
        }
        group.alive[2] = 0;
        for (unsigned j = 0u; j < 6u; ++j, ++k) {
            pm3r_can_frame f;
            coning_compact(&f, k, k * STEP_US);
            fake_group_send(&group, &f);
        }
        for (unsigned node = 0u; node < 2u; ++node) {
            assert_int_equal(group.drive[node].state, PM3R_DRIVE_FAULT);
            assert_int_equal(group.drive[node].fault, PM3R_DRIVE_FAULT_PEER);
        }
    }
}

/* The step check (pm3r_plausible.h) holds for SetpointCompact as for Setpoint (both are decoded
 * into one setpoint first): phi_x bit 25 (1/64 rad, in range) of setpoint 10 flipped is refused
 * and counted in bad range, and 11 is taken with the gap flagged; the same stream in Setpoint
 * frames is refused alike. */
static void test_setpoint_compact_step_check(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        for (int compact = 0; compact <= 1; ++compact) {
            enabled(&drive[0], &port[0], kVariants[v], PM3R_DRIVE_PROFILE_VERIFICATION);
            for (unsigned k = 0; k < 20u; ++k) {
                pm3r_can_frame f;
                if (compact) {
                    coning_compact(&f, k, k * STEP_US);
                } else {
                    coning_setpoint(&f, (uint16_t)k, k * STEP_US);
                }
                if (k == 10u && compact) {
                    /* Bit 17 of its 2^-23 rad: the same 1/64 rad. */
                    struct pm3r_can_setpoint_compact_t c;
                    assert_int_equal(pm3r_can_setpoint_compact_unpack(&c, f.data, f.len), 0);
                    c.phi_x ^= INT32_C(1) << 17;
                    (void)pm3r_can_setpoint_compact_pack(f.data, &c, sizeof f.data);
                } else if (k == 10u) {
                    struct pm3r_can_setpoint_t c;
                    assert_int_equal(pm3r_can_setpoint_unpack(&c, f.data, f.len), 0);
                    c.phi_x ^= INT32_C(1) << 25;
                    (void)pm3r_can_setpoint_pack(f.data, &c, sizeof f.data);
                }
                fake_send_frame(&drive[0], &port[0], &f);
            }
            assert_int_equal(drive[0].cnt.bad_range, 1u);
            assert_int_equal(drive[0].cnt.setpoints, 19u);
            assert_int_equal(drive[0].cnt.seq_gap, 1u);
            assert_int_equal(drive[0].state, PM3R_DRIVE_ENABLED);
        }
    }
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_default_is_verification),
               cmocka_unit_test(test_set_mode_profile),
               cmocka_unit_test(test_compact_carries_the_status),
               cmocka_unit_test(test_request_status),
               cmocka_unit_test(test_setpoint_compact),
               cmocka_unit_test(test_setpoint_compact_checks),
               cmocka_unit_test(test_group_in_compact),
               cmocka_unit_test(test_setpoint_compact_step_check))
