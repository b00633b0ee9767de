/* Host harness for the tests: decodes stdin, prints one line per accepted frame
 *   frame <seq> <flags> <count> <pulse0> <pulse1> ...
 * and a last line
 *   stats <frames> <crc_errors> <header_errors> <skipped> */
#include <stdio.h>

#include "facear_frame.h"

int main(void)
{
    facear_decoder_t dec;
    facear_frame_t frame;
    int c;
    unsigned i;
    facear_decoder_init(&dec);
    while ((c = getchar()) != EOF) {
        int got = facear_decoder_feed(&dec, (uint8_t)c, &frame);
        while (got) {
            printf("frame %u %u %u", frame.seq, frame.flags, frame.count);
            for (i = 0; i < frame.count; i++) {
                printf(" %u", frame.pulse_us[i]);
            }
            printf("\n");
            got = facear_decoder_next(&dec, &frame);
        }
    }
    printf("stats %lu %lu %lu %lu\n", (unsigned long)dec.frames, (unsigned long)dec.crc_errors,
           (unsigned long)dec.header_errors, (unsigned long)dec.skipped);
    return 0;
}
