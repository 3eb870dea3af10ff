/* pm3r_port_linux.h: the pm3r port (pm3r_port.h) on Linux SocketCAN: one raw CAN socket with
 * CAN FD frames (CAN_RAW_FD_FRAMES), non-blocking, bound to one interface; CLOCK_MONOTONIC for
 * the compute times. In open loop the servo loops are not there: the last cycle's setpoints
 * are kept for the status and for inspection; in closed loop the plant bus stands in for the
 * encoder and the motor (pm3r_linux_plant_open). */
#ifndef PM3R_PORT_LINUX_H
#define PM3R_PORT_LINUX_H

#include <stddef.h>
#include <stdint.h>

#include "pm3r/pm3r_port.h"

/* Frames one receive call takes at most (pm3r_linux_can's queue). */
#define PM3R_LINUX_RX_BATCH 16u

typedef struct pm3r_linux_can {
    int fd;                /* the raw CAN socket, or -1 */
    int timing;            /* 1: clock_ns reads CLOCK_MONOTONIC; 0: reads 0 (--no-timing) */
    uint64_t servo_writes; /* cycles that handed setpoints to the (absent) servo loops */
    pm3r_servo_cmd servo;  /* the last of them */
    /* Closed loop: the plant bus (firmware/protocol/pm3r_plant.dbc), a second raw CAN FD
     * socket that receives PlantEncoder only. encoder_read sends PlantQuery on its first call,
     * then waits up to plant_wait_us for a PlantEncoder newer than the last one used (the
     * lockstep's bounded wait; in real time until the next cycle is due on the drive's grid,
     * the horizon plus plant_wait_us, one cycle) and returns 0 when none came (lockstep: then
     * it waits no more until a frame comes again: the drive holds in FAULT without stalling).
     * torque_write sends PlantTorque_node with the cycle of the encoder frame used. */
    uint8_t plant_open;        /* 1: plant_fd is the plant bus socket */
    int plant_fd;
    uint8_t node;              /* 1..3: this drive's count and PlantTorque ID */
    uint32_t plant_wait_us;
    uint8_t queried, have_cycle;
    uint8_t plant_lost;        /* the last wait timed out: no more waits until a frame comes */
    uint32_t cycle;            /* the PlantEncoder cycle last used */
    /* plant_restarts: PlantEncoder frames of a cycle before the last one used, from a plant
     * started again (its cycles begin at 0 again); the drive follows it from there. */
    uint64_t encoder_frames, encoder_timeouts, torque_writes, plant_errors, plant_restarts;
    /* The power stage's fault code (the axis fault()): 0. A Linux host has no power stage of
     * its own (pm3r-plant stands in for motor and driver); a program that watches one sets it. */
    int32_t power_fault;
    /* Receive times (SO_TIMESTAMPNS, the kernel's CLOCK_REALTIME stamp taken as the frame came
     * in, moved to CLOCK_MONOTONIC by realtime_off_ns): can_recv hands a frame on only if it
     * came before horizon_ns (ns of CLOCK_MONOTONIC; INT64_MAX: no limit), else keeps it in
     * `pending` for the call after the horizon has moved. In real time pm3r-drive sets the
     * horizon to the time of the next control cycle, so that a frame is handled after the
     * cycles before it came and before those after it, however late the process reads it: a
     * stalled drive catches up on its own clock as if it had taken every frame as it came
     * (the ENABLE to first setpoint wait, a peer's silence). rx_ns: the stamp of the frame
     * can_recv returned last. */
    int64_t horizon_ns;
    int64_t realtime_off_ns;   /* CLOCK_REALTIME - CLOCK_MONOTONIC (pm3r_linux_can_sync_clock) */
    int64_t rx_ns;
    /* Frames read but not yet handed on, oldest first: one recvmmsg takes up to
     * PM3R_LINUX_RX_BATCH waiting (a system call costs tens of us in a User-mode Linux guest,
     * where a drive gets a setpoint and two peers' statuses a cycle); some wait while
     * rx_head < rx_count. */
    uint8_t rx_head, rx_count;
    int8_t rx_bad[PM3R_LINUX_RX_BATCH]; /* 1: that datagram was no CAN frame (PORT_ERR_IO) */
    int64_t rx_at[PM3R_LINUX_RX_BATCH];
    pm3r_can_frame rx_frame[PM3R_LINUX_RX_BATCH];
    uint64_t rx_stamped, rx_unstamped; /* frames with and without the kernel's stamp */
    uint64_t rx_calls;                 /* recvmmsg calls that returned frames */
    /* Real time: the socket is read at most until it is found drained once per wake-up
     * (pm3r_linux_can_woke): every frame stamped before the cycles of this wake-up was in the
     * socket when it was read (they are all in the past), so a second read would find only
     * later ones, which the next wake-up's cycles take. 0 (lockstep): no such limit. */
    uint8_t rx_per_wake, rx_drained;
} pm3r_linux_can;

/* Plant bus IDs and lengths (pm3r_plant.dbc). */
#define PM3R_PLANT_ID_TORQUE 0x200u /* + node */
#define PM3R_PLANT_ID_ENCODER 0x210u
#define PM3R_PLANT_ID_QUERY 0x21Fu
#define PM3R_PLANT_TORQUE_LEN 12u
#define PM3R_PLANT_ENCODER_LEN 20u
#define PM3R_PLANT_QUERY_LEN 8u

/* Opens the plant bus `channel` for node (checks as pm3r_linux_can_open). Returns 0, or -1
 * with a message in err. */
int pm3r_linux_plant_open(pm3r_linux_can *c, const char *channel, uint8_t node, uint32_t wait_us,
                          char *err, size_t err_len);

/* The plant frames, by the code generated from pm3r_plant.dbc (build/gen/protocol/
 * pm3r_plant_can.{c,h}), as CAN FD frames. unpack_encoder returns 0 with the cycle and this
 * node's count, -1 for a frame that is not a PlantEncoder of the right length. */
void pm3r_plant_pack_torque(pm3r_can_frame *f, uint8_t node, uint32_t cycle, int32_t tau_raw,
                            uint8_t flags);
void pm3r_plant_pack_query(pm3r_can_frame *f, uint8_t node);
/* The port's torque (2^-PM3R_TORQUE_FB N*m) in PlantTorque.tau's 2^-24 N*m, rounded to
 * nearest (halves up). */
int32_t pm3r_plant_tau_from_port(int32_t tau_raw);
int pm3r_plant_unpack_encoder(const pm3r_can_frame *f, uint8_t node, uint32_t *cycle,
                              int32_t *count);

/* Opens `channel` after checking that it exists, is a CAN interface, is up and takes CAN FD
 * (MTU 72). Returns 0, or -1 with a message naming the channel and the fix in err (for example
 * "vcan0: no such CAN interface"). */
int pm3r_linux_can_open(pm3r_linux_can *c, const char *channel, char *err, size_t err_len);

void pm3r_linux_can_close(pm3r_linux_can *c);

/* CLOCK_MONOTONIC in ns, and realtime_off_ns taken anew (before each batch of frames: a step
 * of the wall clock moves the stamps of the frames after it only). */
int64_t pm3r_linux_mono_ns(void);
void pm3r_linux_can_sync_clock(pm3r_linux_can *c);

/* Whether a frame stamped rx_ns (CLOCK_MONOTONIC ns) is handed on under horizon_ns: it came
 * before the horizon. */
int pm3r_linux_frame_due(int64_t rx_ns, int64_t horizon_ns);

/* Real time: the timer woke the loop (its expiries read); the socket may be read again. */
void pm3r_linux_can_woke(pm3r_linux_can *c);

/* Fills *port with this port's functions and c as their context (c need not be open yet). */
void pm3r_linux_port(pm3r_linux_can *c, pm3r_port *port);

/* Conversions between the kernel's struct canfd_frame (as raw bytes of `nbytes`, CAN_MTU for
 * a classic frame, CANFD_MTU for an FD one) and pm3r_can_frame. from_kernel returns 0, or -1
 * for a size that is neither; to_kernel returns the size to write. */
int pm3r_linux_frame_from_kernel(const void *kernel, size_t nbytes, pm3r_can_frame *out);
size_t pm3r_linux_frame_to_kernel(const pm3r_can_frame *in, void *kernel, size_t kernel_size);

#endif
