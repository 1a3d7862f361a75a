/* Register fakes for the host driver tests (built with -DFW_FAKE_REGS): every register access
 * of the drivers lands in fake_read / fake_write, which model RCC (the ready bits follow their
 * enables unless the crystal is "missing"), I2C1 with an MPU-6050 on it (or a NACK, or a dead
 * peripheral that never sets a flag, as in QEMU), and DMA2/SPI1 enough to see a transfer
 * started, finished or stuck. The I2C events are logged as text for the tests to compare. */
#ifndef FAKE_REGS_H
#define FAKE_REGS_H

#include <stdint.h>

enum { FAKE_I2C_OK, FAKE_I2C_NACK, FAKE_I2C_DEAD, FAKE_I2C_WRONG_ID, FAKE_I2C_STUCK };

void fake_reset(void);
void fake_i2c_mode(int mode);
void fake_rcc_crystal(int present);
void fake_dma_stuck(int stuck);   /* the stream's EN bit never clears by itself */
uint8_t *fake_mpu_regs(void);     /* the MPU-6050's 128 registers */
const char *fake_i2c_log(void);   /* "S A68W W75 S A68R R68 P ..." */
uint32_t fake_reads(uint32_t addr); /* reads of a register since fake_reset */
uint32_t fake_peek(uint32_t addr);  /* a register's value without counting a read */
uint32_t fake_writes(uint32_t addr);
uint32_t fake_last_write(uint32_t addr); /* the value last written, before the model acts */

#endif
