/* The host build of the page's C (web_main.c and the firmware's C), for the check that the
 * WebAssembly build gives the same bytes: reads one line "AX AY" (accelerations in g along the
 * patch's x and y, hexadecimal floats, so no decimal rounding) per frame from stdin, or "n" for
 * a frame without a reading, and writes each frame's LED_COUNT * 3 wire bytes to stdout, then,
 * with the argument "positions", its PBF_N positions (x, y float32, the host's byte order). */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

uint32_t web_frame(void);
void web_init(void);
void web_set_accel(float ax_g, float ay_g);
const uint8_t *web_wire(void);
const void *web_positions(void);
uint32_t web_led_count(void);
uint32_t web_n(void);

int main(int argc, char **argv)
{
    char line[256];
    int positions = argc > 1 && strcmp(argv[1], "positions") == 0;
    web_init();
    while (fgets(line, sizeof line, stdin)) {
        if (line[0] != 'n') {
            char *end;
            float ax = strtof(line, &end);
            float ay = strtof(end, NULL);
            web_set_accel(ax, ay);
        }
        web_frame();
        if (fwrite(web_wire(), 1, web_led_count() * 3u, stdout) != web_led_count() * 3u)
            return 1;
        if (positions && fwrite(web_positions(), 8, web_n(), stdout) != web_n())
            return 1;
    }
    return 0;
}
