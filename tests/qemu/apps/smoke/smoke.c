/* smoke.c: proves the startup code, the linker scripts and the semihosting path on each board
 * before (and independently of) the pm3r core. The QEMU runner's own checks use it: a passing
 * run, a failing exit status, a hang and a fault must each be told apart.
 *   smoke hello            prints a line and a float sum, exits 0
 *   smoke exit N           exits with status N
 *   smoke copy IN OUT      copies file IN to OUT through semihosted fopen/fread/fwrite
 *   smoke hang             never returns (the runner's timeout must catch it)
 *   smoke fault            executes a permanently undefined instruction (the fault handler) */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Sum of 1/k for k = 1..n in single precision: exercises the FPU (or soft float) and .data. */
static volatile int harmonic_terms = 10;

static int smoke_copy(const char *in_path, const char *out_path)
{
    FILE *in = fopen(in_path, "rb");
    if (in == NULL) {
        fprintf(stderr, "smoke: cannot open %s\n", in_path);
        return 2;
    }
    FILE *out = fopen(out_path, "wb");
    if (out == NULL) {
        fprintf(stderr, "smoke: cannot create %s\n", out_path);
        (void)fclose(in);
        return 2;
    }
    unsigned char buf[256];
    size_t n;
    int status = 0;
    while ((n = fread(buf, 1, sizeof buf, in)) > 0) {
        if (fwrite(buf, 1, n, out) != n) {
            status = 2;
            break;
        }
    }
    if (ferror(in)) {
        status = 2;
    }
    (void)fclose(in);
    if (fclose(out) != 0) {
        status = 2;
    }
    return status;
}

int main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "hello") == 0) {
        float sum = 0.0f;
        for (int k = 1; k <= harmonic_terms; ++k) {
            sum += 1.0f / (float)k;
        }
        /* H_10 = 7381/2520 = 2.928968...; printed in millionths to keep doubles out. */
        printf("smoke: hello from %s, H_10 = %ld e-6\n", argv[0], (long)(sum * 1e6f + 0.5f));
        return 0;
    }
    if (argc >= 3 && strcmp(argv[1], "exit") == 0) {
        return atoi(argv[2]);
    }
    if (argc >= 4 && strcmp(argv[1], "copy") == 0) {
        return smoke_copy(argv[2], argv[3]);
    }
    if (argc >= 2 && strcmp(argv[1], "hang") == 0) {
        for (;;) {
            __asm__ volatile("" ::: "memory");
        }
    }
    if (argc >= 2 && strcmp(argv[1], "fault") == 0) {
        __asm__ volatile("udf #0");
    }
    fprintf(stderr, "usage: smoke hello | exit N | copy IN OUT | hang | fault\n");
    return 64;
}
