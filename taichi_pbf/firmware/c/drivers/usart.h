/* USART1 transmit (PA9), polled with a bounded wait per byte: the board test's mirror of the
 * wire bytes (QEMU writes what it sends to `-serial file:`), and a debug console. */
#ifndef FW_USART_H
#define FW_USART_H

#include <stdint.h>

void usart_init(uint32_t pclk2_hz, uint32_t baud);
/* Returns the bytes sent before a timeout (n when all went). */
int usart_write(const void *data, int n);

#endif
