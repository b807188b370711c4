/*
 * Logger shim for the fmi2 crate.
 *
 * The FMI 2.0 logger callback takes a printf-style format and C varargs.
 * Stable Rust cannot define a C-variadic function, so this file defines it:
 * it formats the message with vsnprintf and hands the finished string to a
 * Rust function whose address travels inside the component environment.
 *
 * The memory callbacks live here too so that Rust needs no libc bindings.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

/* Signature of the Rust sink: (user, instanceName, status, category, text). */
typedef void (*tclrl_fmi2_sink_fn)(void *user, const char *instance_name,
                                   int status, const char *category,
                                   const char *text);

/* What the importer passes as fmi2ComponentEnvironment. Layout must match
 * `LoggerEnvironment` in src/ffi.rs (#[repr(C)]). */
typedef struct {
    tclrl_fmi2_sink_fn sink;
    void *user;
} tclrl_fmi2_environment;

void tclrl_fmi2_logger(void *environment, const char *instance_name,
                       int status, const char *category, const char *format,
                       ...) {
    char stack_buffer[1024];
    char *text = stack_buffer;
    char *heap_buffer = NULL;
    int needed;
    va_list args;
    va_list args_copy;

    if (format == NULL) {
        format = "(null message)";
    }

    va_start(args, format);
    va_copy(args_copy, args);
    needed = vsnprintf(stack_buffer, sizeof stack_buffer, format, args);
    va_end(args);

    if (needed < 0) {
        text = "(logger: message could not be formatted)";
    } else if ((size_t)needed >= sizeof stack_buffer) {
        heap_buffer = (char *)malloc((size_t)needed + 1);
        if (heap_buffer != NULL) {
            vsnprintf(heap_buffer, (size_t)needed + 1, format, args_copy);
            text = heap_buffer;
        }
        /* else: keep the truncated stack copy, still NUL-terminated. */
    }
    va_end(args_copy);

    {
        const tclrl_fmi2_environment *env =
            (const tclrl_fmi2_environment *)environment;
        if (env != NULL && env->sink != NULL) {
            env->sink(env->user, instance_name, status, category, text);
        } else {
            /* The FMU lost our environment pointer: do not drop the text. */
            fprintf(stderr, "[fmi2 %s] %s: %s\n",
                    instance_name ? instance_name : "?",
                    category ? category : "", text);
        }
    }
    free(heap_buffer);
}

void *tclrl_fmi2_calloc(size_t count, size_t size) {
    return calloc(count, size);
}

void tclrl_fmi2_free(void *object) {
    free(object);
}
