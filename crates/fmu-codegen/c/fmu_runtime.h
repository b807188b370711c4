/* Interface between the fixed runtime (fmu_runtime.c: FMI API, solver,
 * event handling) and the generated model (model.c: equations). */
#ifndef TCLRL_FMU_RUNTIME_H
#define TCLRL_FMU_RUNTIME_H

#include "fmu_fmi2.h"

#if defined(__GNUC__) && !defined(_WIN32)
#define FMU_INTERNAL __attribute__((visibility("hidden")))
#else
#define FMU_INTERNAL
#endif

/* How a variable may be set through fmi2SetXXX. */
enum {
    FMU_SET_NEVER = 0,       /* calculated: algebraics, derivatives, calculated starts */
    FMU_SET_BEFORE_INIT = 1, /* initial="exact": Instantiated and Initialization Mode */
    FMU_SET_ALWAYS = 2,      /* inputs */
    FMU_SET_TUNABLE = 3      /* tunable parameters: before initialisation, between
                              * communication steps (CS) and in Event Mode (ME) */
};

/* The model's variables; every array is owned by the instance. */
typedef struct {
    double time;
    double *r;     /* Real variables, indexed by value reference: states first, then der(states) */
    int *b;        /* Boolean variables (0/1) */
    int *i;        /* Integer variables */
    double *pre_r; /* values at the start of the current event iteration step (pre) */
    int *pre_b;
    int *pre_i;
    int *rel;  /* frozen relation values, one per event indicator */
    int *cond; /* last value of every when-branch condition (edge detection) */
    double *cp; /* parameter-only subexpressions, computed by fmu_model_parameters */
    double *dx; /* where fmu_model_eval writes der(states): r + n_states, except
                 * while the solver evaluates a stage into its own vector */
} ModelData;

typedef struct {
    const char *guid;
    const char *identifier;
    int n_real, n_bool, n_int;
    int n_states;
    int n_rel;
    int n_cond;
    int n_cp; /* length of ModelData.cp */
    int n_disc_real, n_disc_bool, n_disc_int;
    const unsigned char *real_set, *bool_set, *int_set;
    const char *const *real_names, *const *bool_names, *const *int_names;
    const int *disc_real, *disc_bool, *disc_int;
    /* Per relation: FMU_QUIET_FALL / FMU_QUIET_RISE if that change of its
     * value needs no event (read only by when conditions, in which it cannot
     * make any condition rise): the frozen value is then just updated at the
     * end of the step. */
    const unsigned char *rel_quiet;
    /* Per relation: 1 if fmu_model_relation evaluates it alone from the
     * states rel_state_idx[rel_state_ptr[k] .. rel_state_ptr[k + 1]) (it
     * reads no algebraic variable), so event location need not evaluate the
     * whole model. */
    const unsigned char *rel_fast;
    const int *rel_state_ptr, *rel_state_idx;
    /* Per relation: +1 if true on the side lhs > rhs (> and >=), -1 if on
     * lhs < rhs (< and <=), 0 for == and !=: the orientation of its Model
     * Exchange event indicator. */
    const signed char *rel_dir;
    /* Per relation: 0, or a time event that changes exactly at the
     * threshold fmu_model_time_event returns: 1 if it is false before it
     * (time >= e), 2 if true before it (time < e). */
    const unsigned char *rel_time;
    int n_time_rel;        /* the relations with rel_time != 0 ... */
    const int *time_rel;   /* ... in index order */
} ModelInfo;

#define FMU_QUIET_FALL 1
#define FMU_QUIET_RISE 2

FMU_INTERNAL extern const ModelInfo fmu_model_info;
/* Default (literal) start values; everything else is zero on entry. */
FMU_INTERNAL void fmu_model_defaults(ModelData *m);
/* Calculated parameters and the parameter-only subexpressions (cp): at
 * initialisation and again after a tunable parameter changed. */
FMU_INTERNAL void fmu_model_parameters(ModelData *m);
/* fmu_model_parameters, then calculated start values of states/discretes. */
FMU_INTERNAL void fmu_model_initial(ModelData *m);
/* Assignments then derivatives, with relations frozen at m->rel. */
FMU_INTERNAL void fmu_model_eval(ModelData *m);
/* Event indicators g[k] = lhs - rhs and the relations' current values now[k]. */
FMU_INTERNAL void fmu_model_relations(const ModelData *m, double *g, int *now);
/* Threshold e of time-event relation k (see ModelInfo.rel_time), with the
 * present parameters and discrete variables; HUGE_VAL for other relations. */
FMU_INTERNAL double fmu_model_time_event(const ModelData *m, int k);
/* Relation k only: g[k] and now[k] as fmu_model_relations computes them. */
FMU_INTERNAL void fmu_model_relation(const ModelData *m, int k, double *g, int *now);
/* When-branches: fire (if allowed) on false->true edges, update m->cond.
 * Returns the number of conditions that changed value. */
FMU_INTERNAL int fmu_model_whens(ModelData *m, int allow_fire);

#endif
