/* I2C1 master, polled, 400 kHz, for the MPU-6050. Every wait on a status flag is bounded
 * (i2c_init sizes the bound from the bus clock); an error sends STOP, and a timeout also
 * resets the peripheral, so the next transaction starts from a clean bus. */
#ifndef FW_I2C_H
#define FW_I2C_H

#include <stdint.h>

enum { I2C_OK = 0, I2C_NACK = -1, I2C_TIMEOUT = -2, I2C_BUS_ERROR = -3 };

/* Pins (board.h: FW_I2C_SCL_*, FW_I2C_SDA_*) as open-drain alternate function, the bus timing
 * for `pclk1_hz`, `timeout_us` the longest wait on one flag. */
void i2c_init(uint32_t pclk1_hz, uint32_t timeout_us);

int i2c_write_reg(uint8_t addr, uint8_t reg, uint8_t value);
/* n >= 1 registers from `reg` on (the device auto-increments). */
int i2c_read_regs(uint8_t addr, uint8_t reg, uint8_t *buf, int n);

/* Polls of a flag before a timeout (what i2c_init computed). */
extern uint32_t i2c_spins;

#endif
