/* pm3r_param.h: the drive's parameter service (docs/params.md, firmware/protocol/pm3r.dbc
 * ParamRequest_N / ParamReply_N) and the rules a machine obeys.
 *
 * The service reads and writes each scalar of the drive's machine and each servo gain by
 * index (pm3r_param_table.h, generated from tools/machine_schema.py), and takes a whole set
 * (the machine's scalars, then the servo gains) as a segmented transfer named by its CRC-32,
 * the set's ID (Heartbeat param_id), which therefore covers both. A write or a set is applied only in IDLE, atomically: it is checked by
 * pm3r_param_check (the rules), prepared by pm3r_drive_prepare_machine (the core's and the
 * servo's own checks, nothing of the drive touched), stored by the port if it stores sets
 * (pm3r_port.store.write), and only then put in force; a refusal at any step changes nothing
 * and is counted.
 *
 * Two halves, so that a q31 drive's control cycle stays free of floating point: the frame
 * handler (pm3r_param_on_request, called by pm3r_drive_handle_frame) only copies bytes and
 * answers at once what needs no check; a write or a set's commit waits for pm3r_param_work,
 * which the port calls outside the control cycle (its main loop) and which answers it. */
#ifndef PM3R_PARAM_H
#define PM3R_PARAM_H

#include <stddef.h>
#include <stdint.h>

#include "pm3r_machine.h"
#include "pm3r_param_table.h"

/* A set: every index, the machine's scalars and then the servo gains, as IEEE-754 binary64,
 * little-endian, in index order. */
#define PM3R_PARAM_SET_COUNT PM3R_PARAM_COUNT
#define PM3R_PARAM_SET_BYTES (PM3R_PARAM_SET_COUNT * 8u)
/* SET_DATA carries 7 scalars (value_0..value_6); the last segment's unused ones are 0. */
#define PM3R_PARAM_SEGMENT_SCALARS 7u
#define PM3R_PARAM_SEGMENTS ((PM3R_PARAM_SET_COUNT + PM3R_PARAM_SEGMENT_SCALARS - 1u) / PM3R_PARAM_SEGMENT_SCALARS)

/* The DBC's value tables (ParamRequest op, ParamReply result and reason). */
typedef enum pm3r_param_op {
    PM3R_PARAM_OP_READ = 0,
    PM3R_PARAM_OP_WRITE = 1,
    PM3R_PARAM_OP_SET_BEGIN = 2,
    PM3R_PARAM_OP_SET_DATA = 3,
    PM3R_PARAM_OP_SET_COMMIT = 4,
    PM3R_PARAM_OP_SET_ABORT = 5
} pm3r_param_op;

typedef enum pm3r_param_result {
    PM3R_PARAM_OK = 0,
    PM3R_PARAM_REFUSED_STATE = 1,
    PM3R_PARAM_BAD_INDEX = 2,
    PM3R_PARAM_INVALID = 3,
    PM3R_PARAM_BAD_CRC = 4,
    PM3R_PARAM_INCOMPLETE = 5,
    PM3R_PARAM_BAD_OP = 6,
    PM3R_PARAM_STORE_FAILED = 7,
    PM3R_PARAM_BUSY = 8
} pm3r_param_result;

typedef enum pm3r_param_reason {
    PM3R_PARAM_REASON_NONE = 0,
    PM3R_PARAM_REASON_NOT_FINITE = 1,
    PM3R_PARAM_REASON_NOT_POSITIVE = 2,
    PM3R_PARAM_REASON_NEGATIVE = 3,
    PM3R_PARAM_REASON_NOT_SYMMETRIC = 4,
    PM3R_PARAM_REASON_NOT_POSITIVE_DEFINITE = 5,
    PM3R_PARAM_REASON_TRIANGLE = 6,
    PM3R_PARAM_REASON_NOT_UNIT = 7,
    PM3R_PARAM_REASON_AT_CENTRE = 8,
    PM3R_PARAM_REASON_COM_OUTSIDE = 9,
    PM3R_PARAM_REASON_STROKE_ORDER = 10,
    PM3R_PARAM_REASON_INDEX_MIN = 11,
    PM3R_PARAM_REASON_CORE = 12,
    PM3R_PARAM_REASON_SERVO = 13,
    PM3R_PARAM_REASON_SCHEMA = 14
} pm3r_param_reason;

/* The schema's rule of a field (pm3r_param_table.h). */
enum { PM3R_PARAM_RULE_NUMBER = 0, PM3R_PARAM_RULE_POSITIVE = 1, PM3R_PARAM_RULE_NON_NEGATIVE = 2 };

/* A verdict of the rules: the reason (NONE: the machine obeys them) and the index of the first
 * scalar of the field it concerns. */
typedef struct pm3r_param_verdict {
    uint8_t reason;
    uint16_t index;
} pm3r_param_verdict;

/* The service's state, a member of pm3r_drive. */
typedef struct pm3r_param_state {
    pm3r_machine machine;  /* the set's machine in force, as it was received or loaded (its
                            * gains are the drive's config's) */
    uint32_t id;           /* the set's ID: pm3r_param_id(&machine, &drive's config) */
    uint8_t set[PM3R_PARAM_SET_BYTES]; /* the set being received */
    uint32_t set_id;       /* SET_BEGIN's ID */
    uint16_t segments;     /* bit s: segment s arrived */
    uint8_t receiving;     /* a SET_BEGIN came, and no commit or abort since */
    uint8_t work;          /* deferred to pm3r_param_work: 0 none, or OP_WRITE, OP_SET_COMMIT */
    uint8_t work_token;
    uint16_t work_index;
    uint8_t work_value[8]; /* WRITE's value, binary64 little-endian */
    uint32_t fault_peer_id; /* fault PARAMS: the ID the peer reported */
    uint32_t cnt_refused;  /* requests refused since boot */
} pm3r_param_state;

/* CRC-32 as zlib.crc32: IEEE 802.3, reflected polynomial 0xEDB88320, initial value and final
 * XOR 0xFFFFFFFF. crc is the CRC so far (0 to begin); pm3r_param_crc32(0, "123456789", 9) is
 * 0xCBF43926. */
uint32_t pm3r_param_crc32(uint32_t crc, const void *bytes, size_t n);

struct pm3r_drive_config;

/* A set is a machine and the servo gains of a drive configuration (its kp, fv, fi,
 * following_error_max; nothing else of it). Scalar k of that set (k < PM3R_PARAM_SET_COUNT). */
double pm3r_param_value(const pm3r_machine *m, const struct pm3r_drive_config *gains, unsigned k);
/* The set as bytes and back (binary64 little-endian, whatever the target's order); decode
 * writes the machine and the gains of *gains, nothing else of it. */
void pm3r_param_encode(const pm3r_machine *m, const struct pm3r_drive_config *gains,
                       uint8_t out[PM3R_PARAM_SET_BYTES]);
void pm3r_param_decode(const uint8_t in[PM3R_PARAM_SET_BYTES], pm3r_machine *m,
                       struct pm3r_drive_config *gains);
/* The set's ID: the CRC-32 of its bytes. */
uint32_t pm3r_param_id(const pm3r_machine *m, const struct pm3r_drive_config *gains);
/* Each gain's own rule (finite, and its field's: positive or non-negative), as a WRITE's; the
 * servo's rules on the gains as a whole come with pm3r_drive_prepare_machine. 0, or -1 with
 * the gain's index in v. */
int pm3r_param_check_gains(const struct pm3r_drive_config *gains, pm3r_param_verdict *v);

/* The rules on the drive's machine, the parameter library's (host/src/params.cpp,
 * pm3r_params_check) on the fields the drive carries: every value finite; each field's own
 * rule (positive, non-negative); the platform's inertia symmetric (to 1e-12 of its largest
 * entry), positive definite, its principal moments within the triangle inequality (to 1e-12);
 * each e a unit vector (to 1e-9), each a away from O'; each strut's centre below its length;
 * each stroke ordered; the guard's thresholds below 1. Both front ends of the drive apply
 * them: a machine file (pm3r_linux_load_machine, a stored set) and the bus. Returns 0 with
 * v->reason NONE, or -1 with the first rule broken. Bounded time, no heap. */
int pm3r_param_check(const pm3r_machine *m, pm3r_param_verdict *v);

/* The JSON path of index k ("chains[1].strut.length", "servo.kp") or NULL; the reason's
 * text ("must be positive"). */
const char *pm3r_param_name(unsigned k);
const char *pm3r_param_reason_str(unsigned reason);

struct pm3r_drive;

/* Carries out a queued write or commit and answers it; returns 1 if there was one, else 0.
 * The port calls it outside the control cycle. Bounded time (the rules, one preparation of
 * the core and the servo as pm3r_drive_init's, one CRC over a set, the port's store). */
int pm3r_param_work(struct pm3r_drive *d);

#endif
