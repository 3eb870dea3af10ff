/* test_drive_profile.c: the answer profiles (SET_MODE profile) and SetpointCompact, for both
 * variants. VERIFICATION (the default) answers each setpoint with Status; COMPACT with the
 * Compact frame, whose fields must equal the full Status's of a second drive fed the same
 * frames in VERIFICATION (the same values, packed otherwise), and REQUEST_STATUS turns the
 * next answer into the full Status. SetpointCompact must give the very Status the Setpoint of
 * the same values gives. In a group of three, Compact frames keep the group stop's silence
 * watch satisfied, and a killed peer still stops the others. */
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

/* A coning setpoint at t, as Setpoint or as SetpointCompact. dddphi is rounded to the compact
 * frame's 2^-1 rad/s^3 first, so that both frames carry the same values. */
static void coning_setpoint(pm3r_can_frame *f, uint16_t seq, uint32_t t_us, int compact)
{
    double v[4][3];
    fake_coning(1e-6 * (double)t_us, v);
    int32_t raw[4][3];
    const int fb[3] = {PM3R_WIRE_FB_PHI, PM3R_WIRE_FB_DPHI, PM3R_WIRE_FB_DDPHI};
    for (int q = 0; q < 3; ++q) {
        for (int i = 0; i < 3; ++i) {
            assert_int_equal(fake_to_raw(v[q][i], fb[q], &raw[q][i]), 0);
        }
    }
    int32_t half[3];
    for (int i = 0; i < 3; ++i) {
        assert_int_equal(fake_to_raw(v[3][i], 1, &half[i]), 0);
        raw[3][i] = half[i] * 65536; /* 2^-1 -> 2^-17 rad/s^3 */
    }
    if (!compact) {
        fake_setpoint_raw(f, seq, t_us, raw);
        return;
    }
    struct pm3r_can_setpoint_compact_t s;
    memset(&s, 0, sizeof s);
    s.seq = seq;
    s.time_us = t_us;
    s.phi_x = raw[0][0];
    s.phi_y = raw[0][1];
    s.phi_z = raw[0][2];
    s.dphi_x = raw[1][0];
    s.dphi_y = raw[1][1];
    s.dphi_z = raw[1][2];
    s.ddphi_x = raw[2][0];
    s.ddphi_y = raw[2][1];
    s.ddphi_z = raw[2][2];
    s.dddphi_x = (int16_t)half[0];
    s.dddphi_y = (int16_t)half[1];
    s.dddphi_z = (int16_t)half[2];
    memset(f, 0, sizeof *f);
    f->id = PM3R_CAN_SETPOINT_COMPACT_FRAME_ID;
    f->len = PM3R_CAN_SETPOINT_COMPACT_LENGTH;
    f->flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
    (void)pm3r_can_setpoint_compact_pack(f->data, &s, sizeof f->data);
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
        coning_setpoint(&f, 0u, 0u, 0);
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

/* Drive 0 in COMPACT, drive 1 in VERIFICATION, the same setpoints: every Compact frame holds
 * the full Status's values, and its seq the low 8 bits of the setpoint's. */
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
            coning_setpoint(&f, seq, k * STEP_US, 0);
            fake_send_frame(&drive[0], &port[0], &f);
            fake_send_frame(&drive[1], &port[1], &f);
        }
        assert_int_equal(fake_port_count_id(&port[0], PM3R_CAN_STATUS_1_FRAME_ID), 0u);
        assert_int_equal(fake_port_count_id(&port[0], PM3R_CAN_COMPACT_1_FRAME_ID), n);
        assert_int_equal(fake_port_count_id(&port[1], PM3R_CAN_STATUS_1_FRAME_ID), n);
        unsigned gaps = 0u;
        int32_t tau_max = 0;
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
            assert_int_equal(c.tau, st.tau);
            assert_int_equal(c.theta_cmd, st.theta_cmd);
            assert_int_equal(c.omega_cmd, st.omega_cmd);
            assert_int_equal(c.following_error, 0); /* open loop */
            gaps += c.flag_seq_gap;
            tau_max = st.tau > tau_max ? st.tau : tau_max;
        }
        /* Not a vacuous comparison: the drive streamed, with torque, and saw the gap once. */
        assert_int_equal(gaps, 1u);
        assert_true(tau_max > 1000);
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
            coning_setpoint(&f, (uint16_t)k, k * STEP_US, 0);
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

/* SetpointCompact gives the same answers as the Setpoint of the same values; its frame checks
 * are Setpoint's. */
static void test_setpoint_compact(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        enabled(&drive[0], &port[0], kVariants[v], PM3R_DRIVE_PROFILE_VERIFICATION);
        enabled(&drive[1], &port[1], kVariants[v], PM3R_DRIVE_PROFILE_VERIFICATION);
        const unsigned n = 40u;
        for (unsigned k = 0; k < n; ++k) {
            pm3r_can_frame f, g;
            coning_setpoint(&f, (uint16_t)k, k * STEP_US, 1);
            coning_setpoint(&g, (uint16_t)k, k * STEP_US, 0);
            fake_send_frame(&drive[0], &port[0], &f);
            fake_send_frame(&drive[1], &port[1], &g);
        }
        assert_int_equal(drive[0].cnt.setpoints, n);
        assert_int_equal(fake_port_count_id(&port[0], PM3R_CAN_STATUS_1_FRAME_ID), n);
        for (unsigned k = 0; k < n; ++k) {
            assert_same_status(fake_port_find_id(&port[0], PM3R_CAN_STATUS_1_FRAME_ID, k),
                               fake_port_find_id(&port[1], PM3R_CAN_STATUS_1_FRAME_ID, k));
        }
        /* Checks: a wrong length, and dddphi one LSB past +-1e4 rad/s^3 (20000 at 2^-1). */
        pm3r_can_frame f;
        coning_setpoint(&f, (uint16_t)n, n * STEP_US, 1);
        pm3r_can_frame g = f;
        g.len = 64u;
        uint32_t before = drive[0].cnt.bad_length;
        fake_send_frame(&drive[0], &port[0], &g);
        assert_int_equal(drive[0].cnt.bad_length, before + 1u);
        struct pm3r_can_setpoint_compact_t c;
        assert_int_equal(pm3r_can_setpoint_compact_unpack(&c, f.data, f.len), 0);
        for (int sign = -1; sign <= 1; sign += 2) {
            c.dddphi_y = (int16_t)(sign * 20001);
            (void)pm3r_can_setpoint_compact_pack(g.data, &c, sizeof g.data);
            g.len = f.len;
            before = drive[0].cnt.bad_range;
            fake_send_frame(&drive[0], &port[0], &g);
            assert_int_equal(drive[0].cnt.bad_range, before + 1u);
        }
        assert_int_equal(drive[0].cnt.setpoints, n);
        c.dddphi_y = 20000; /* at the limit: taken */
        (void)pm3r_can_setpoint_compact_pack(g.data, &c, sizeof g.data);
        fake_send_frame(&drive[0], &port[0], &g);
        assert_int_equal(drive[0].cnt.setpoints, n + 1u);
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
            coning_setpoint(&f, (uint16_t)k, k * STEP_US, 1);
            fake_group_send(&group, &f);
        }
        for (unsigned node = 0u; node < 3u; ++node) {
            assert_int_equal(group.drive[node].state, PM3R_DRIVE_ENABLED);
            assert_int_equal(fake_port_count_id(&group.port[node], PM3R_CAN_COMPACT_1_FRAME_ID + node), 50u);
        }
        group.alive[2] = 0;
        for (unsigned j = 0u; j < 6u; ++j, ++k) {
            pm3r_can_frame f;
            coning_setpoint(&f, (uint16_t)k, k * STEP_US, 1);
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
                coning_setpoint(&f, (uint16_t)k, k * STEP_US, compact);
                if (k == 10u && compact) {
                    struct pm3r_can_setpoint_compact_t c;
                    assert_int_equal(pm3r_can_setpoint_compact_unpack(&c, f.data, f.len), 0);
                    c.phi_x ^= INT32_C(1) << 25;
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

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_default_is_verification),
        cmocka_unit_test(test_set_mode_profile),
        cmocka_unit_test(test_compact_carries_the_status),
        cmocka_unit_test(test_request_status),
        cmocka_unit_test(test_setpoint_compact),
        cmocka_unit_test(test_group_in_compact),
        cmocka_unit_test(test_setpoint_compact_step_check),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
