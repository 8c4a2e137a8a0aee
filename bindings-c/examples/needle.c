/* One needle-insertion trial through the passivity pipeline, on the sim devices, with a 0.2 s delay
 * each way, in simulated time: prints the peak penetration, the completion time and the energy.
 *
 *   ./needle [delay_s] [K|C|KC]
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "haptix.h"

int main(int argc, char **argv) {
    haptix_needle_config cfg;
    haptix_needle_result r;
    haptix_status s;
    haptix_needle_config_default(&cfg);
    if (argc > 1) cfg.delay = atof(argv[1]);
    if (argc > 2) {
        if (strcmp(argv[2], "K") == 0) cfg.feedback = HAPTIX_FEEDBACK_K;
        else if (strcmp(argv[2], "C") == 0) cfg.feedback = HAPTIX_FEEDBACK_C;
        else cfg.feedback = HAPTIX_FEEDBACK_KC;
    }
    cfg.max_time = 10.0; /* simulated seconds: the operator ends a trial within a few */
    s = haptix_needle_run(&cfg, &r);
    if (s != HAPTIX_STATUS_OK) {
        char msg[512];
        haptix_last_error(msg, sizeof msg, NULL);
        fprintf(stderr, "haptix_needle_run: %s: %s\n", haptix_status_describe(s), msg);
        return 1;
    }
    printf("delay %.3f s, feedback %u\n", cfg.delay, (unsigned)cfg.feedback);
    printf("peak_penetration_mm %.4f\n", r.peak_penetration * 1e3);
    printf("completion_time_s %.3f\n", r.completion_time);
    printf("stopped_at_s %.3f\n", r.stopped_at);
    printf("energy_generated_J %.6f\n", r.energy_generated);
    printf("punctures %llu\n", (unsigned long long)r.punctures);
    printf("ticks %llu\n", (unsigned long long)r.ticks);
    printf("ended_by_operator %u\n", (unsigned)r.ended_by_operator);
    return 0;
}
