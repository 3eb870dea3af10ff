/* test_drive_peer.c: group stop (pm3r/pm3r_peer.h) with three drives on one fake bus
 * (fake_group: every frame a drive sends reaches the other two, in bus order). Default config:
 * cycle 100 us, watchdog 5000 us, heartbeat 100 ms, group stop after 3 silent setpoint
 * periods or 3 heartbeat periods. Every expected time below is worked out from the rules of
 * pm3r_peer.h in the test's comment; "killed" is a drive that takes and sends nothing more. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r/pm3r_peer.h"
#include "pm3r_can.h"
#include "test_main.h"

static fake_group g;

static pm3r_drive *drive(unsigned node)
{
    return &g.drive[node - 1u];
}

static fake_port *port(unsigned node)
{
    return &g.port[node - 1u];
}

static void setpoint_frame(pm3r_can_frame *f, uint16_t seq, uint32_t t_us)
{
    double v[4][3];
    fake_coning((double)t_us * 1e-6, v);
    assert_int_equal(fake_setpoint(f, seq, t_us, v[0], v[1], v[2], v[3]), 0);
}

static void stream(uint16_t seq, uint32_t t_us)
{
    pm3r_can_frame f;
    setpoint_frame(&f, seq, t_us);
    fake_group_send(&g, &f);
}

static void enable_all(void)
{
    for (unsigned n = 1u; n <= 3u; ++n) {
        fake_group_command(&g, n, PM3R_DRIVE_CMD_ENABLE, n);
        assert_int_equal(drive(n)->state, PM3R_DRIVE_ENABLED);
    }
}

static size_t fault_count(unsigned node)
{
    return fake_port_count_id(port(node), PM3R_DRIVE_ID_FAULT + node);
}

static struct pm3r_can_fault_1_t fault_frame(unsigned node)
{
    struct pm3r_can_fault_1_t ft;
    assert_int_equal(fake_port_fault(port(node), PM3R_DRIVE_ID_FAULT + node, 0u, &ft), 0);
    return ft;
}

/* Drive `node`'s Fault frame, checked to name a peer fault of drive `peer`. */
static struct pm3r_can_fault_1_t peer_fault(unsigned node, int peer)
{
    const struct pm3r_can_fault_1_t ft = fault_frame(node);
    assert_int_equal(ft.fault, PM3R_DRIVE_FAULT_PEER);
    assert_int_equal(ft.detail, peer);
    return ft;
}

/* The status node sent for seq; fails if there is none. */
static struct pm3r_can_status_1_t status_of(unsigned node, uint16_t seq)
{
    const uint32_t id = PM3R_DRIVE_ID_STATUS + node;
    for (size_t i = fake_port_count_id(port(node), id); i-- > 0u;) {
        struct pm3r_can_status_1_t st;
        assert_int_equal(fake_port_status(port(node), id, i, &st), 0);
        if (st.seq == seq) {
            return st;
        }
    }
    fail_msg("node %u: no status for seq %u", node, (unsigned)seq);
    struct pm3r_can_status_1_t none;
    memset(&none, 0, sizeof none);
    return none;
}

static int has_status(unsigned node, uint16_t seq)
{
    const uint32_t id = PM3R_DRIVE_ID_STATUS + node;
    for (size_t i = 0; i < fake_port_count_id(port(node), id); ++i) {
        struct pm3r_can_status_1_t st;
        assert_int_equal(fake_port_status(port(node), id, i, &st), 0);
        if (st.seq == seq) {
            return 1;
        }
    }
    return 0;
}

/* The result of node's newest acknowledgement. */
static unsigned last_result(unsigned node)
{
    const uint32_t id = PM3R_DRIVE_ID_HEARTBEAT + node;
    struct pm3r_can_heartbeat_1_t hb;
    assert_int_equal(fake_port_heartbeat(port(node), id, FAKE_LAST, &hb), 0);
    return hb.last_result;
}

/* A Fault_N frame as drive `node` would send it. */
static void fault_frame_of(pm3r_can_frame *f, unsigned node, unsigned fault, int core_status,
                           uint16_t seq)
{
    const struct pm3r_can_fault_1_t ft = {.fault = (uint8_t)fault, .core_status = (int8_t)core_status,
                                          .state_before = PM3R_DRIVE_ENABLED, .seq = seq};
    uint8_t buf[PM3R_CAN_FAULT_1_LENGTH];
    assert_int_equal(pm3r_can_fault_1_pack(buf, &ft, sizeof buf), PM3R_CAN_FAULT_1_LENGTH);
    fake_fd_frame(f, PM3R_DRIVE_ID_FAULT + node, buf, (uint8_t)sizeof buf);
}

/* Drive `node` restarted: a fresh pm3r_drive on a fresh port, booted (it has heard no one). */
static void restart(unsigned node)
{
    const pm3r_drive_config config = drive(node)->config;
    pm3r_port p;
    fake_port_init(port(node), &p);
    assert_int_equal(pm3r_drive_init(drive(node), &config, &pm3r_machine_by_name("default")->machine, &p), 0);
    g.alive[node - 1u] = 1;
    g.routed[node - 1u] = 0u;
    assert_int_equal(pm3r_drive_start(drive(node)), 0);
    fake_group_settle(&g);
}

/* The safe output (pm3r_drive.h): servo on, holding theta, no speed, no torque. */
static void assert_safe_output(unsigned node, float theta)
{
    const pm3r_servo_cmd *s = &port(node)->servo;
    assert_int_equal(s->active, 1);
    assert_int_equal(s->hold, 1);
    assert_true(s->omega == 0.0f);
    assert_true(s->tau == 0.0f);
    assert_true(s->theta == theta);
}

/* A lockstep group (peer timeout `periods`), every drive enabled, setpoints 0 .. n - 1 streamed
 * at 1 kHz. */
static void lockstep_streamed(unsigned periods, uint16_t n)
{
    assert_int_equal(fake_group_init(&g, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP, periods), 0);
    enable_all();
    for (uint16_t k = 0; k < n; ++k) {
        stream(k, k * 1000u);
    }
}

/* Every drive enabled again, setpoints from .. to - 1 at 1 kHz: each answered ENABLED by all
 * three. */
static void streams_again(uint16_t from, uint16_t to)
{
    enable_all();
    fake_group_clear_tx(&g);
    for (uint16_t k = from; k < to; ++k) {
        stream(k, k * 1000u);
        for (unsigned n = 1u; n <= 3u; ++n) {
            assert_int_equal(status_of(n, k).state, PM3R_DRIVE_ENABLED);
        }
    }
}

/* Three drives streaming together never stop one another. */
static void test_group_streams_clean(void **s)
{
    (void)s;
    assert_int_equal(fake_group_init(&g, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP, 3u), 0);
    enable_all();
    for (uint16_t k = 0; k < 300u; ++k) {
        fake_group_clear_tx(&g);
        stream(k, k * 1000u);
        for (unsigned n = 1u; n <= 3u; ++n) {
            assert_int_equal(status_of(n, k).state, PM3R_DRIVE_ENABLED);
            assert_int_equal(fault_count(n), 0u);
        }
    }
}

/* A peer's Fault frame while streaming: both others stop at once, naming it, in the safe
 * output with theta where the last valid step left it. */
static void test_peer_fault_frame_enabled(void **s)
{
    (void)s;
    lockstep_streamed(3u, 5u);
    const float theta1 = port(1)->servo.theta, theta2 = port(2)->servo.theta;
    g.alive[2] = 0;
    fake_group_clear_tx(&g);
    pm3r_can_frame f;
    fault_frame_of(&f, 3u, PM3R_DRIVE_FAULT_CORE, -2, 4u);
    fake_group_send(&g, &f);
    for (unsigned n = 1u; n <= 2u; ++n) {
        assert_int_equal(drive(n)->state, PM3R_DRIVE_FAULT);
        assert_int_equal(drive(n)->fault, PM3R_DRIVE_FAULT_PEER);
        assert_int_equal(fault_count(n), 1u);
        const struct pm3r_can_fault_1_t ft = peer_fault(n, 3);
        assert_int_equal(ft.state_before, PM3R_DRIVE_ENABLED);
        assert_int_equal(ft.seq, 4u);
    }
    assert_safe_output(1u, theta1);
    assert_safe_output(2u, theta2);
}

/* A peer's Fault frame in IDLE: the other two go to FAULT too (servo on, holding). */
static void test_peer_fault_frame_idle(void **s)
{
    (void)s;
    assert_int_equal(fake_group_init(&g, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP, 3u), 0);
    g.alive[1] = 0;
    fake_group_clear_tx(&g);
    pm3r_can_frame f;
    fault_frame_of(&f, 2u, PM3R_DRIVE_FAULT_WATCHDOG, 0, 0u);
    fake_group_send(&g, &f);
    for (unsigned n = 1u; n <= 3u; n += 2u) {
        assert_int_equal(drive(n)->state, PM3R_DRIVE_FAULT);
        const struct pm3r_can_fault_1_t ft = peer_fault(n, 2);
        assert_int_equal(ft.state_before, PM3R_DRIVE_IDLE);
        assert_safe_output(n, 0.0f);
        /* ENABLE is refused in FAULT, and CLEAR_FAULT while the peer is still faulted. */
        fake_group_command(&g, n, PM3R_DRIVE_CMD_CLEAR_FAULT, 9u);
        assert_int_equal(drive(n)->state, PM3R_DRIVE_FAULT);
        assert_int_equal(last_result(n), PM3R_DRIVE_RESULT_REFUSED_STATE);
    }
}

/* Lockstep, a peer killed after answering setpoint 9 (t = 9 ms, 1 kHz): setpoint k at t finds
 * its newest status at 9000 us; silence is 9000 < t - N * 1000, first true for t = 13000 with
 * N = 3 (14000, 15000 ok for N = 5: first at 15000). So the drives answer 10..12 (N = 3)
 * ENABLED and setpoint 13 in FAULT: N periods after setpoint 10, the first the peer missed. */
static void silent_lockstep(unsigned periods)
{
    lockstep_streamed(periods, 10u);
    assert_true(has_status(3u, 9u));
    g.alive[2] = 0;
    fake_group_clear_tx(&g);
    const uint16_t fault_at = (uint16_t)(10u + periods);
    for (uint16_t k = 10; k <= fault_at; ++k) {
        stream(k, k * 1000u);
        for (unsigned n = 1u; n <= 2u; ++n) {
            const struct pm3r_can_status_1_t st = status_of(n, k);
            assert_int_equal(st.state, k < fault_at ? PM3R_DRIVE_ENABLED : PM3R_DRIVE_FAULT);
            assert_int_equal(fault_count(n), k < fault_at ? 0u : 1u);
        }
    }
    for (unsigned n = 1u; n <= 2u; ++n) {
        const struct pm3r_can_fault_1_t ft = peer_fault(n, 3);
        assert_int_equal(ft.time_us, fault_at * 1000u);
        assert_int_equal(status_of(n, fault_at).fault, PM3R_DRIVE_FAULT_PEER);
        assert_int_equal(status_of(n, fault_at).tau_cmd, 0);
    }
}

static void test_peer_silent_lockstep_3(void **s)
{
    (void)s;
    silent_lockstep(3u);
}

static void test_peer_silent_lockstep_5(void **s)
{
    (void)s;
    silent_lockstep(5u);
}

/* Real time: setpoint k at k ms, sent 3 ahead; cycles every 100 us from t = 0 (the first
 * setpoint). Returns after the cycle at t_end. kill_at: the cycle after which drive 3 dies. */
static void run_realtime(uint32_t t_end, uint32_t kill_at, uint16_t last_seq)
{
    for (uint16_t k = 0; k < 3u; ++k) {
        stream(k, k * 1000u);
    }
    uint16_t next = 3u;
    for (uint32_t t = 0u; t <= t_end; t += 100u) {
        if (t % 1000u == 0u && next <= last_seq && t / 1000u + 3u == next) {
            stream(next, next * 1000u);
            ++next;
        }
        fake_group_tick(&g);
        if (t == kill_at) {
            g.alive[2] = 0;
        }
    }
}

/* Real time, drive 3 killed at t = 9.5 ms: its newest status is that of t = 9 ms (L). At
 * the cycle at T the others judge on min(T, newest setpoint) = T: silent once T - L > 3000,
 * first at the cycle T = L + 3100: 12.1 ms, 2.6 ms after the kill. Drive 1's cycle comes
 * first on this bus: drive 2 takes its Fault frame (PEER, naming 3) before its own cycle of
 * 12.1 ms, its clock still at 12.0 ms, and names 3 too. */
static void test_peer_silent_realtime(void **s)
{
    (void)s;
    assert_int_equal(fake_group_init(&g, PM3R_DRIVE_F32, PM3R_DRIVE_REALTIME, 3u), 0);
    enable_all();
    fake_group_clear_tx(&g);
    run_realtime(20000u, 9500u, 40u);
    struct pm3r_can_status_1_t last3;
    assert_int_equal(fake_port_status(port(3u), PM3R_DRIVE_ID_STATUS + 3u, FAKE_LAST, &last3), 0);
    assert_int_equal(last3.time_us, 9000u);
    for (unsigned n = 1u; n <= 2u; ++n) {
        assert_int_equal(drive(n)->state, PM3R_DRIVE_FAULT);
        const struct pm3r_can_fault_1_t ft = peer_fault(n, 3);
        assert_int_equal(ft.time_us, last3.time_us + (n == 1u ? 3100u : 3000u));
        assert_int_equal(fault_count(n), 1u);
    }
}

/* Real time, the stream stops for everyone (the newest setpoint is 10 at 10 ms): no peer is
 * silent (judged up to 10 ms only), each drive trips its own watchdog, at the first cycle more
 * than 5000 us past 10 ms (15.1 ms), even the one that sees the others' WATCHDOG first. */
static void test_stream_stop_is_the_watchdogs(void **s)
{
    (void)s;
    assert_int_equal(fake_group_init(&g, PM3R_DRIVE_F32, PM3R_DRIVE_REALTIME, 3u), 0);
    enable_all();
    fake_group_clear_tx(&g);
    run_realtime(30000u, UINT32_MAX, 10u);
    for (unsigned n = 1u; n <= 3u; ++n) {
        assert_int_equal(fault_count(n), 1u);
        const struct pm3r_can_fault_1_t ft = fault_frame(n);
        assert_int_equal(ft.fault, PM3R_DRIVE_FAULT_WATCHDOG);
        assert_int_equal(ft.seq, 10u);
        assert_int_equal(ft.time_us, 15100u);
    }
}

/* Real time in IDLE: heartbeats every 100 ms of each drive's clock (all at 0 here). Drive 2
 * killed at 350 ms, after its heartbeat of the 300 ms cycle. A frame is taken between cycles,
 * on the clock of the drive's last cycle: drive 1 (whose 300 ms cycle came first) at 300 ms,
 * drive 3 at 299.9 ms. So drive 3 times out first, at the first cycle more than 3 heartbeat
 * periods later, 600 ms, naming 2; drive 1 takes drive 3's Fault frame in the same round,
 * before its own timeout would come at 600.1 ms, and names 2 as well (where it began). */
static void test_peer_heartbeat_timeout_idle(void **s)
{
    (void)s;
    assert_int_equal(fake_group_init(&g, PM3R_DRIVE_F32, PM3R_DRIVE_REALTIME, 3u), 0);
    fake_group_clear_tx(&g);
    for (uint32_t t = 0u; t <= 700000u; t += 100u) {
        fake_group_tick(&g);
        if (t == 350000u) {
            g.alive[1] = 0;
        }
        if (t == 599900u) {
            assert_int_equal(drive(1u)->state, PM3R_DRIVE_IDLE);
            assert_int_equal(drive(3u)->state, PM3R_DRIVE_IDLE);
        }
    }
    for (unsigned n = 1u; n <= 3u; n += 2u) {
        assert_int_equal(drive(n)->state, PM3R_DRIVE_FAULT);
        const struct pm3r_can_fault_1_t ft = peer_fault(n, 2);
        assert_int_equal(ft.state_before, PM3R_DRIVE_IDLE);
        assert_int_equal(ft.time_us, 600000u);
        assert_safe_output(n, 0.0f);
    }
}

/* A peer killed mid-stream, then restarted: ENABLE and CLEAR_FAULT are refused while it is
 * missing (the restarted drive itself refuses ENABLE until it has heard both), accepted once
 * it is back, and the three stream again. */
static void test_missing_peer_comes_back(void **s)
{
    (void)s;
    lockstep_streamed(3u, 10u);
    g.alive[2] = 0;
    for (uint16_t k = 10; k <= 13u; ++k) {
        stream(k, k * 1000u);
    }
    assert_int_equal(drive(1u)->state, PM3R_DRIVE_FAULT);
    assert_int_equal(drive(2u)->state, PM3R_DRIVE_FAULT);
    fake_group_command(&g, 1u, PM3R_DRIVE_CMD_CLEAR_FAULT, 20u);
    assert_int_equal(drive(1u)->state, PM3R_DRIVE_FAULT);
    assert_int_equal(last_result(1u), PM3R_DRIVE_RESULT_REFUSED_STATE);

    restart(3u);
    fake_group_command(&g, 3u, PM3R_DRIVE_CMD_ENABLE, 21u); /* it has heard neither yet */
    assert_int_equal(drive(3u)->state, PM3R_DRIVE_IDLE);
    assert_int_equal(last_result(3u), PM3R_DRIVE_RESULT_REFUSED_STATE);
    for (unsigned n = 1u; n <= 2u; ++n) {
        fake_group_command(&g, n, PM3R_DRIVE_CMD_CLEAR_FAULT, 22u);
        assert_int_equal(drive(n)->state, PM3R_DRIVE_IDLE);
        assert_int_equal(last_result(n), PM3R_DRIVE_RESULT_OK);
    }
    streams_again(100, 110u);
}

/* Drive 1 alone trips its watchdog (a hole only it received) at its newest setpoint 4, the
 * others' newest too: for them the stream stopped, they keep holding it. The next setpoint
 * stops them (PEER, naming 1). Then: CLEAR_FAULT of 2 refused while 1 is in its own fault;
 * 1 clears; its ENABLE is refused while 2 and 3 are faulted; they clear; all three enable. */
static void test_faulted_peer_blocks_enable_and_clear(void **s)
{
    (void)s;
    lockstep_streamed(3u, 5u);
    pm3r_can_frame f;
    setpoint_frame(&f, 5u, 4000u + 20000u);
    assert_int_equal(fake_port_inject(port(1u), &f), 0);
    fake_group_settle(&g);
    assert_int_equal(drive(1u)->fault, PM3R_DRIVE_FAULT_WATCHDOG);
    assert_int_equal(drive(2u)->state, PM3R_DRIVE_ENABLED);
    assert_int_equal(drive(3u)->state, PM3R_DRIVE_ENABLED);

    fake_group_clear_tx(&g);
    stream(5u, 5000u);
    for (unsigned n = 2u; n <= 3u; ++n) {
        assert_int_equal(status_of(n, 5u).state, PM3R_DRIVE_FAULT);
        (void)peer_fault(n, 1);
    }
    fake_group_command(&g, 2u, PM3R_DRIVE_CMD_CLEAR_FAULT, 30u);
    assert_int_equal(drive(2u)->state, PM3R_DRIVE_FAULT);
    assert_int_equal(last_result(2u), PM3R_DRIVE_RESULT_REFUSED_STATE);
    fake_group_command(&g, 1u, PM3R_DRIVE_CMD_CLEAR_FAULT, 31u);
    assert_int_equal(drive(1u)->state, PM3R_DRIVE_IDLE);
    fake_group_command(&g, 1u, PM3R_DRIVE_CMD_ENABLE, 32u);
    assert_int_equal(drive(1u)->state, PM3R_DRIVE_IDLE);
    assert_int_equal(last_result(1u), PM3R_DRIVE_RESULT_REFUSED_STATE);
    for (unsigned n = 2u; n <= 3u; ++n) {
        fake_group_command(&g, n, PM3R_DRIVE_CMD_CLEAR_FAULT, 33u);
        assert_int_equal(drive(n)->state, PM3R_DRIVE_IDLE);
    }
    streams_again(50, 55u);
}

/* A peer's WATCHDOG fault holding setpoint s, this drive's newest being 4 (lockstep, the
 * peer killed so that only its hand-made Fault frame speaks): s = 4, or 6 (newer: this drive
 * is behind, and moves on towards where the peer holds) is the stream stopping, left to this
 * drive's own watchdog, until a setpoint newer than s comes: s + 1 stops it. s = 3 (older: the
 * peer lost setpoints this drive has) stops it at once. */
static void watchdog_peer(uint16_t s, int stops_at_once)
{
    lockstep_streamed(3u, 5u);
    g.alive[2] = 0;
    pm3r_can_frame f;
    fault_frame_of(&f, 3u, PM3R_DRIVE_FAULT_WATCHDOG, 0, s);
    fake_group_clear_tx(&g);
    fake_group_send(&g, &f);
    for (uint16_t k = 5u; k <= (uint16_t)(s + 1u); ++k) {
        stream(k, k * 1000u);
        for (unsigned n = 1u; n <= 2u; ++n) {
            const int stopped = stops_at_once || k == s + 1u;
            assert_int_equal(drive(n)->state, stopped ? PM3R_DRIVE_FAULT : PM3R_DRIVE_ENABLED);
            if (stops_at_once) {
                assert_int_equal(drive(n)->cnt.setpoints, 5u); /* none used after the stop */
            } else {
                assert_int_equal(status_of(n, k).state, stopped ? PM3R_DRIVE_FAULT : PM3R_DRIVE_ENABLED);
            }
        }
    }
    for (unsigned n = 1u; n <= 2u; ++n) {
        assert_int_equal(drive(n)->fault, PM3R_DRIVE_FAULT_PEER);
        assert_int_equal(fault_frame(n).detail, 3);
    }
}

static void test_peer_watchdog_at_the_stream_end(void **s)
{
    (void)s;
    watchdog_peer(4u, 0);
    watchdog_peer(6u, 0);
    watchdog_peer(3u, 1);
}

/* Group stop off (0 periods): a peer's Fault frame and a dead peer change nothing. */
static void test_group_stop_off(void **s)
{
    (void)s;
    assert_int_equal(fake_group_init(&g, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP, 0u), 0);
    enable_all();
    g.alive[2] = 0;
    pm3r_can_frame f;
    fault_frame_of(&f, 3u, PM3R_DRIVE_FAULT_CORE, -2, 0u);
    fake_group_send(&g, &f);
    for (uint16_t k = 0; k < 10u; ++k) {
        stream(k, k * 1000u);
    }
    assert_int_equal(drive(1u)->state, PM3R_DRIVE_ENABLED);
    assert_int_equal(drive(2u)->state, PM3R_DRIVE_ENABLED);
}

/* A peer's Compact answer names its setpoint by the low 8 bits of its seq only; in real time
 * it answers the setpoint at its clock, up to the buffer's depth (PM3R_DRIVE_KNOTS - 1 = 31)
 * behind the newest the watch has seen. Setpoints 0..34 at 1 ms; drive 2's Compact for
 * setpoint 3 (31 behind 34) is that setpoint: its status time becomes 3000 us. With 16
 * remembered setpoints it was not found and the peer stayed silent since the stream's start. */
static void test_compact_answers_the_oldest_buffered_setpoint(void **s)
{
    (void)s;
    pm3r_peer_watch w;
    pm3r_peer_init(&w, 1u, 3u, 0u, 3u, 100000u, 1);
    for (uint16_t k = 0; k <= 34u; ++k) {
        pm3r_peer_setpoint(&w, 1000u * k, k);
    }
    const struct pm3r_can_compact_1_t c = {.seq = 3u, .state = 2u};
    pm3r_can_frame f;
    uint8_t buf[PM3R_CAN_COMPACT_1_LENGTH];
    assert_int_equal(pm3r_can_compact_1_pack(buf, &c, sizeof buf), (int)PM3R_CAN_COMPACT_1_LENGTH);
    fake_fd_frame(&f, PM3R_CAN_COMPACT_1_FRAME_ID + 1u, buf, (uint8_t)sizeof buf);
    assert_int_equal(pm3r_peer_frame(&w, &f, 0u), 0u);
    const pm3r_peer *p2 = w.peer[0].node == 2u ? &w.peer[0] : &w.peer[1];
    assert_int_equal(p2->node, 2u);
    assert_int_equal(p2->status_us, 3000u);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_group_streams_clean),
               cmocka_unit_test(test_peer_fault_frame_enabled),
               cmocka_unit_test(test_peer_fault_frame_idle),
               cmocka_unit_test(test_peer_silent_lockstep_3),
               cmocka_unit_test(test_peer_silent_lockstep_5),
               cmocka_unit_test(test_peer_silent_realtime),
               cmocka_unit_test(test_stream_stop_is_the_watchdogs),
               cmocka_unit_test(test_peer_heartbeat_timeout_idle),
               cmocka_unit_test(test_missing_peer_comes_back),
               cmocka_unit_test(test_faulted_peer_blocks_enable_and_clear),
               cmocka_unit_test(test_peer_watchdog_at_the_stream_end),
               cmocka_unit_test(test_group_stop_off),
               cmocka_unit_test(test_compact_answers_the_oldest_buffered_setpoint))
