/* pm3r_port.h: what the pm3r drive application (pm3r_drive.h) needs from the machine it runs
 * on: a CAN FD interface, a clock to time its steps, and the axis' servo loops to hand its
 * setpoints to. One struct of function pointers plus a context pointer, as littlefs's
 * lfs_config: the application never calls the hardware or the OS itself.
 *
 * Ports in this repository:
 *   firmware/port/linux/    SocketCAN (raw CAN FD socket), timerfd, the pm3r-drive program
 *   firmware/port/cortexm/  a mailbox abstraction over the CAN controller, SysTick clock
 *   tests/support/fake_port a queue-backed fake that injects faults, for the unit tests
 *
 * The cycle timer is the port's side of the contract: in real-time mode the port calls
 * pm3r_drive_tick once per control cycle (timerfd expiry, timer interrupt); in lockstep mode
 * the setpoints' time stamps drive the cycles and the port only calls pm3r_drive_poll when
 * frames arrive. Every callback is called from the thread (or interrupt level) that calls the
 * pm3r_drive functions, never concurrently. */
#ifndef PM3R_PORT_H
#define PM3R_PORT_H

#include <stdint.h>

/* Largest CAN FD payload, bytes. */
#define PM3R_CAN_MAX_LEN 64u

/* pm3r_can_frame.flags */
#define PM3R_CAN_FLAG_FD 0x01u  /* a CAN FD frame (else classic CAN) */
#define PM3R_CAN_FLAG_BRS 0x02u /* CAN FD bit-rate switch */
#define PM3R_CAN_FLAG_EXT 0x04u /* 29-bit extended identifier */
#define PM3R_CAN_FLAG_RTR 0x08u /* classic remote request (no data) */
#define PM3R_CAN_FLAG_ERR 0x10u /* an error frame reported by the controller */

/* One frame as the application sees it, whatever the controller. */
typedef struct pm3r_can_frame {
    uint32_t id;                    /* 11-bit (or, with PM3R_CAN_FLAG_EXT, 29-bit) identifier */
    uint8_t len;                    /* payload bytes: 0..8, 12, 16, 20, 24, 32, 48 or 64 */
    uint8_t flags;                  /* PM3R_CAN_FLAG_* */
    uint8_t data[PM3R_CAN_MAX_LEN]; /* bytes past len are zero on send */
} pm3r_can_frame;

/* Negative results of the port's functions. */
typedef enum pm3r_port_err {
    PM3R_PORT_ERR_AGAIN = -1, /* the transmit queue is full: try later (the frame is dropped) */
    PM3R_PORT_ERR_IO = -2,    /* the controller or the OS reported an error */
    PM3R_PORT_ERR_DOWN = -3   /* the interface is down or gone */
} pm3r_port_err;

/* What one control cycle hands to the axis' servo loops. */
typedef struct pm3r_servo_cmd {
    float theta;    /* rad, motor angle setpoint: 2 pi q / lead */
    float omega;    /* rad/s, motor speed setpoint: 2 pi qd / lead */
    float tau;      /* N*m, torque feedforward at the motor shaft */
    uint8_t active; /* 1: servo on and following these; 0: servo off (IDLE, BOOT) */
    uint8_t hold;   /* 1: the safe output after a fault (hold theta, omega 0, tau 0) */
    /* The same three setpoints in fixed point, in the Status frame's units (theta_cmd,
     * omega_cmd, tau_cmd), for servo loops without an FPU. Both core variants fill these; only
     * the float drive fills the floats above (a q31 drive leaves them 0: its control cycle has
     * no float). */
    int32_t theta_raw;  /* rad, LSB 2^-20 */
    int32_t omega_raw;  /* rad/s, LSB 2^-17 */
    int32_t tau_raw;    /* N*m, LSB 2^-27 */
    uint8_t saturated;  /* bit 0, 1, 2: theta_raw, omega_raw, tau_raw was clamped to int32 */
} pm3r_servo_cmd;

typedef struct pm3r_port {
    /* Passed back to every function below; the port's own state. */
    void *context;

    /* Queues one frame for transmission without blocking. Returns 0, or a negative
     * pm3r_port_err (the frame is dropped; the drive counts it in cnt_tx_error). */
    int (*can_send)(void *context, const pm3r_can_frame *frame);

    /* Takes the oldest received frame without blocking. Returns 1 with *frame filled, 0 when
     * none is waiting, or a negative pm3r_port_err. */
    int (*can_recv)(void *context, pm3r_can_frame *frame);

    /* A free-running nanosecond count (wraps at 2^32), read around each status step to
     * report its compute time. May be NULL: compute times then read 0. */
    uint32_t (*clock_ns)(void *context);

    /* Takes one cycle's setpoints for the servo loops; called once per control cycle and at
     * once when a fault puts the safe output in place. May be NULL. */
    void (*servo_write)(void *context, const pm3r_servo_cmd *cmd);
} pm3r_port;

#endif
