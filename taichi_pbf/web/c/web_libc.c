/* The memory routines clang may emit calls to for a copy or a clearing loop, for the
 * WebAssembly link only (the host build has libc's). Compiled with -fno-builtin so that these
 * loops are not themselves turned into calls to memcpy and memset. */
#include <stddef.h>

void *memcpy(void *dst, const void *src, size_t n)
{
    unsigned char *d = dst;
    const unsigned char *s = src;
    while (n--)
        *d++ = *s++;
    return dst;
}

void *memset(void *dst, int c, size_t n)
{
    unsigned char *d = dst;
    while (n--)
        *d++ = (unsigned char)c;
    return dst;
}
