/* fake_port.h: a pm3r_port (pm3r/pm3r_port.h) for the drive's unit tests, in the manner of
 * littlefs's emulated block device: frames the test injects are received in order, every frame
 * the drive sends is captured, the clock is deterministic, and faults can be injected (send
 * failures, a receive error). No socket, no timer: lockstep runs are driven by the injected
 * setpoints, real-time runs by the test calling pm3r_drive_tick.
 *
 * Also frame builders for the host side (setpoints, commands, wrenches) through the code
 * generated from the DBC, rounding physical values to the wire's LSB. */
#ifndef PM3R_TEST_FAKE_PORT_H
#define PM3R_TEST_FAKE_PORT_H

#include <stddef.h>
#include <stdint.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r/pm3r_port.h"

#define FAKE_PORT_RX_MAX 64u
#define FAKE_PORT_TX_MAX 4096u
#define FAKE_PORT_ENC_MAX 64u
#define FAKE_PORT_TORQUE_MAX 8192u

typedef struct fake_port {
    pm3r_can_frame rx[FAKE_PORT_RX_MAX]; /* injected, not yet received (a FIFO) */
    size_t rx_head, rx_count;
    pm3r_can_frame tx[FAKE_PORT_TX_MAX]; /* captured, in send order */
    size_t tx_count;
    size_t tx_overflow;                  /* sends beyond FAKE_PORT_TX_MAX (a test bug) */
    size_t sends;                        /* send attempts, failed ones included */
    /* Fault injection. */
    size_t fail_send_from, fail_send_count; /* sends number [from, from + count) fail */
    int fail_send_code;                  /* with this pm3r_port_err (default AGAIN) */
    int recv_error_pending;              /* the next can_recv returns PM3R_PORT_ERR_IO once */
    /* Deterministic clock: each read returns clock_ns, then adds clock_step_ns. */
    uint32_t clock_ns, clock_step_ns;
    /* The servo loops. */
    pm3r_servo_cmd servo;
    size_t servo_writes;
    /* The power stage: fault() returns power_fault (0: fine), each read counted. */
    int32_t power_fault;
    size_t power_reads;
    /* Closed loop. encoder_read returns, in this order of precedence: 0 while encoder_silent
     * (or the port's error encoder_error, if set), the next queued count, the plant's count
     * (plant_inertia > 0), else encoder_count. */
    int32_t enc_queue[FAKE_PORT_ENC_MAX];
    size_t enc_head, enc_count;
    int encoder_silent;
    int encoder_error;                   /* a negative pm3r_port_err, or 0 */
    int32_t encoder_count;
    size_t encoder_reads;
    /* A rigid axis J theta'' = tau (+ tau_load), integrated exactly over each torque_write's
     * cycle of plant_period seconds with the torque held; theta in rad, quantised to
     * plant_cpr counts per revolution (to nearest) when read. */
    double plant_inertia, plant_period, plant_theta, plant_omega, plant_load;
    uint32_t plant_cpr;
    /* Every count encoder_read returned, in order (FAKE_PORT_TORQUE_MAX kept), so that a
     * second drive can be fed the very counts a first one read. */
    int32_t encoder_log[FAKE_PORT_TORQUE_MAX];
    size_t encoder_logged;
    /* Every torque written, in order (FAKE_PORT_TORQUE_MAX kept, the rest counted). */
    int32_t torque_raw[FAKE_PORT_TORQUE_MAX];
    uint8_t torque_flags[FAKE_PORT_TORQUE_MAX];
    size_t torque_writes;
} fake_port;

/* A rigid plant on the port: inertia kg*m^2, cycle s, cpr, starting at rest at theta0 rad. */
void fake_port_plant(fake_port *f, double inertia, double period, uint32_t cpr, double theta0);

/* Queues an encoder count. Returns 0, or -1 when the queue is full. */
int fake_port_encoder_push(fake_port *f, int32_t count);

/* The index-th torque written, N*m (0 past the end). */
double fake_port_torque(const fake_port *f, size_t index);

/* Empties f, sets the clock step to 1000 ns, and fills *port with f's functions. */
void fake_port_init(fake_port *f, pm3r_port *port);

/* fake_port_init, and *config the config of a drive alone on its bus
 * (pm3r_drive_config_alone), for the caller to change before pm3r_drive_init. */
void fake_port_alone(fake_port *f, pm3r_port *port, pm3r_drive_config *config);

/* Queues a frame to be received. Returns 0, or -1 when the queue is full. */
int fake_port_inject(fake_port *f, const pm3r_can_frame *frame);

/* Forgets the captured frames. */
void fake_port_clear_tx(fake_port *f);

/* Captured frames with this ID, and the index-th of them (NULL past the end). */
size_t fake_port_count_id(const fake_port *f, uint32_t id);
const pm3r_can_frame *fake_port_find_id(const fake_port *f, uint32_t id, size_t index);

/* The index-th captured frame with this ID (FAKE_LAST: the newest), unpacked into *out by the
 * generated code: 0, or -1 when there is no such frame or it does not unpack. */
#define FAKE_LAST SIZE_MAX
struct pm3r_can_status_1_t;
struct pm3r_can_fault_1_t;
struct pm3r_can_heartbeat_1_t;
int fake_port_status(const fake_port *f, uint32_t id, size_t index, struct pm3r_can_status_1_t *out);
int fake_port_fault(const fake_port *f, uint32_t id, size_t index, struct pm3r_can_fault_1_t *out);
int fake_port_heartbeat(const fake_port *f, uint32_t id, size_t index, struct pm3r_can_heartbeat_1_t *out);

/* Frame builders (CAN FD, standard ID, the DBC's length). */

/* Frame `id` of `len` bytes from data, CAN FD with bit-rate switch. */
void fake_fd_frame(pm3r_can_frame *f, uint32_t id, const uint8_t *data, uint8_t len);

/* A setpoint from raw wire values [phi, dphi, ddphi, dddphi][x, y, z]. */
void fake_setpoint_raw(pm3r_can_frame *f, uint16_t seq, uint32_t t_us, const int32_t raw[4][3]);
/* A SetpointCompact from raw wire values [phi, dphi, ddphi][x, y, z] (2^-23 rad, 2^-11 rad/s,
 * 2^-7 rad/s^2); seq and t_us cut to their low 8 and 16 bits, as the frame carries them. */
void fake_setpoint_compact_raw(pm3r_can_frame *f, unsigned seq, uint32_t t_us, const int32_t raw[3][3]);
/* A setpoint from SI values, each rounded to nearest at its LSB; returns -1 (frame untouched)
 * when a value does not fit its int32, 0 otherwise. */
int fake_setpoint(pm3r_can_frame *f, uint16_t seq, uint32_t t_us, const double phi[3],
                  const double dphi[3], const double ddphi[3], const double dddphi[3]);
void fake_command(pm3r_can_frame *f, unsigned node, unsigned command, unsigned output_mode,
                  unsigned decomp_stream, unsigned token);
int fake_wrench(pm3r_can_frame *f, const double force[3], const double point[3],
                const double moment[3]);
/* A wrench from raw wire values [force, point, moment][x, y, z] (fake_wrench rounds SI ones). */
void fake_wrench_raw(pm3r_can_frame *f, const int32_t raw[9]);

/* The coning motion of the reference's built-in "coning" trajectory, by hand: phi_x = A sin wt,
 * phi_y = A cos wt, phi_z = 0 (A = 0.15 rad, w = 2 pi rad/s), and its derivatives at t seconds,
 * as v[phi, dphi, ddphi, dddphi][x, y, z]. */
void fake_coning(double t, double v[4][3]);

/* Round to nearest of x * 2^fb as an int32; -1 when out of range (out untouched). */
int fake_to_raw(double x, int fb, int32_t *out);

/* A drive on a fresh fake port with the built-in default machine and the default config but
 * for node, variant and timing, and group stop off (it is alone on its bus: fake_group has
 * peers), started (BOOT -> IDLE, the boot heartbeat captured). Returns pm3r_drive_init's or
 * pm3r_drive_start's result. */
int fake_drive_init(pm3r_drive *d, fake_port *f, unsigned node, pm3r_drive_variant variant,
                    pm3r_drive_timing timing);

/* Injects one frame and lets the drive take it (pm3r_drive_poll), then carries out the
 * parameter service's queued work (pm3r_param_work), as a port's main loop does. */
void fake_send_frame(pm3r_drive *d, fake_port *f, const pm3r_can_frame *frame);

/* Sends the drive a command (output_mode and decomp_stream 0). */
void fake_send_command(pm3r_drive *d, fake_port *f, unsigned command, unsigned token);

/* Three drives, nodes 1..3, on one fake bus with group stop on (pm3r_peer.h): every frame a
 * drive sends is queued to the other two in send order, as vcan delivers it, and a host frame
 * is queued to all three before any of them answers it. A killed drive takes and sends
 * nothing. */
typedef struct fake_group {
    pm3r_drive drive[3];
    fake_port port[3];
    size_t routed[3]; /* frames of port[n].tx already delivered to the others */
    int alive[3];
} fake_group;

/* The default config but for variant, timing and peer_timeout_periods; started, and the boot
 * heartbeats delivered (so each has heard its peers). Returns 0 or the first error. */
int fake_group_init(fake_group *g, pm3r_drive_variant variant, pm3r_drive_timing timing,
                    unsigned peer_timeout_periods);

/* Delivers what the live drives sent since the last call, then lets them take it, until the
 * bus is quiet (bounded). */
void fake_group_settle(fake_group *g);

/* A host frame to every live drive (a broadcast, or a node's Command: each drive sorts out
 * its own), then settles. */
void fake_group_send(fake_group *g, const pm3r_can_frame *frame);

/* A command to one node (output_mode and decomp_stream 0), then settles. */
void fake_group_command(fake_group *g, unsigned node, unsigned command, unsigned token);

/* Real time: one control cycle of each live drive (poll, tick) in node order, then settles. */
void fake_group_tick(fake_group *g);

/* Forgets every port's captured frames. */
void fake_group_clear_tx(fake_group *g);

#endif
