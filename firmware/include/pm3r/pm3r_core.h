/* pm3r_core.h: what the float and fixed-point cores share: sizes and the index order of the
 * torque decomposition. Include pm3r_core_f32.h or pm3r_core_q31.h for the functions. */
#ifndef PM3R_CORE_H
#define PM3R_CORE_H

#define PM3R_NUM_CHAINS 3

/* Causes of the torque (docs/model.md, "Decomposition"): the model is linear in alpha, g and the
 * external wrench, quadratic in omega, with no cross term, so these parts sum to the total. */
typedef enum pm3r_cause {
    PM3R_CAUSE_ACC = 0,  /* terms in the angular acceleration alpha */
    PM3R_CAUSE_VEL = 1,  /* terms in omega (centripetal, Coriolis, gyroscopic) */
    PM3R_CAUSE_GRAV = 2, /* gravity */
    PM3R_CAUSE_EXT = 3,  /* the external wrench on the platform */
    PM3R_NUM_CAUSES = 4
} pm3r_cause;

/* Bodies the torque is split by. */
typedef enum pm3r_body {
    PM3R_BODY_PLATFORM = 0,
    PM3R_BODY_STRUT = 1,
    PM3R_BODY_SLIDER = 2,
    PM3R_BODY_SCREW = 3,
    PM3R_BODY_ROTOR = 4,   /* motor rotor with its coupler */
    PM3R_BODY_EXT = 5,     /* the external wrench */
    PM3R_NUM_BODIES = 6
} pm3r_body;

#endif
