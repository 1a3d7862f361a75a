#include "i2c.h"

#include "board.h"
#include "hw.h"
#include "stm32f4.h"

uint32_t i2c_spins = 1000u;
static uint32_t i2c_pclk1 = 16000000u;

static void pin_af_open_drain(int port, int pin, int af)
{
    REG_SET(RCC_AHB1ENR, 1u << port);
    REG_WR(GPIO_MODER(port), (REG_RD(GPIO_MODER(port)) & ~(3u << (2 * pin))) | (2u << (2 * pin)));
    REG_SET(GPIO_OTYPER(port), 1u << pin);
    REG_WR(GPIO_OSPEEDR(port), REG_RD(GPIO_OSPEEDR(port)) | (2u << (2 * pin)));
    REG_WR(GPIO_PUPDR(port), (REG_RD(GPIO_PUPDR(port)) & ~(3u << (2 * pin))) | (1u << (2 * pin)));
    uint32_t afr = pin < 8 ? GPIO_AFRL(port) : GPIO_AFRH(port);
    int shift = 4 * (pin & 7);
    REG_WR(afr, (REG_RD(afr) & ~(0xFu << shift)) | ((uint32_t)af << shift));
}

static void bus_setup(void)
{
    uint32_t mhz = i2c_pclk1 / 1000000u;
    REG_WR(I2C_CR1, I2C_CR1_SWRST);
    REG_WR(I2C_CR1, 0);
    REG_WR(I2C_CR2, mhz);
    /* Fast mode, duty 2:1: SCL = pclk1 / (3 CCR) <= 400 kHz; rise time 300 ns. */
    uint32_t ccr = (i2c_pclk1 + 3u * 400000u - 1u) / (3u * 400000u);
    REG_WR(I2C_CCR, I2C_CCR_FS | (ccr < 1u ? 1u : ccr));
    REG_WR(I2C_TRISE, mhz * 300u / 1000u + 1u);
    REG_WR(I2C_CR1, I2C_CR1_PE);
}

void i2c_init(uint32_t pclk1_hz, uint32_t timeout_us)
{
    i2c_pclk1 = pclk1_hz;
    /* A flag poll is a load, a test and a branch: about 4 cycles of the core, which runs at
     * least as fast as the bus clock; counting in bus cycles keeps the bound conservative. */
    i2c_spins = pclk1_hz / 1000000u * timeout_us / 4u + 1u;
    REG_SET(RCC_APB1ENR, RCC_APB1ENR_I2C1);
    pin_af_open_drain(FW_I2C_SCL_PORT, FW_I2C_SCL_PIN, FW_I2C_SCL_AF);
    pin_af_open_drain(FW_I2C_SDA_PORT, FW_I2C_SDA_PIN, FW_I2C_SDA_AF);
    bus_setup();
}

/* A slave stopped mid-byte (a reset of the MCU during a read) can hold SDA low for ever; nine
 * clocks on SCL, driven as a plain open-drain output, let it finish its byte and release the
 * line; then the pin goes back to the peripheral. Bounded: nine pulses, no wait on the line. */
static void bus_clear(void)
{
    const int port = FW_I2C_SCL_PORT, pin = FW_I2C_SCL_PIN;
    uint32_t moder = REG_RD(GPIO_MODER(port));
    REG_WR(GPIO_MODER(port), (moder & ~(3u << (2 * pin))) | (1u << (2 * pin)));
    for (int k = 0; k < 18; k++) {
        /* BSRR: set (release: open drain) on even k, reset (low) on odd k */
        REG_WR(GPIO_BSRR(port), (k & 1) ? (1u << (pin + 16)) : (1u << pin));
        for (volatile uint32_t d = 0; d < i2c_pclk1 / 800000u; d++) {
        }
    }
    REG_WR(GPIO_BSRR(port), 1u << pin);
    REG_WR(GPIO_MODER(port), moder);
}

static int fail(int err)
{
    REG_SET(I2C_CR1, I2C_CR1_STOP);
    if (err == I2C_TIMEOUT || err == I2C_BUS_ERROR)
        bus_setup(); /* a stuck peripheral: reset it (the pins keep their set-up) */
    else
        REG_WR(I2C_SR1, 0); /* clear AF */
    return err;
}

/* The bus idle (BUSY clear), after nine clocks and a peripheral reset if it was not. */
static int bus_free(void)
{
    if (hw_wait_clear(I2C_SR2, I2C_SR2_BUSY, i2c_spins))
        return 1;
    bus_clear();
    bus_setup();
    return hw_wait_clear(I2C_SR2, I2C_SR2_BUSY, i2c_spins);
}

/* Wait for `flag` in SR1; a NACK (AF) or a bus error ends the wait early. */
static int wait_sr1(uint32_t flag)
{
    uint32_t spins = i2c_spins;
    while (spins--) {
        uint32_t sr1 = REG_RD(I2C_SR1);
        if (sr1 & flag)
            return I2C_OK;
        if (sr1 & I2C_SR1_AF)
            return I2C_NACK;
        if (sr1 & (I2C_SR1_BERR | I2C_SR1_ARLO))
            return I2C_BUS_ERROR;
    }
    return I2C_TIMEOUT;
}

/* START, the address byte; on return ADDR is cleared (SR1 then SR2 read). */
static int start(uint8_t addr_byte)
{
    int err;
    REG_SET(I2C_CR1, I2C_CR1_START);
    if ((err = wait_sr1(I2C_SR1_SB)) != I2C_OK)
        return err == I2C_NACK ? I2C_BUS_ERROR : err;
    REG_WR(I2C_DR, addr_byte);
    if ((err = wait_sr1(I2C_SR1_ADDR)) != I2C_OK)
        return err;
    (void)REG_RD(I2C_SR1);
    (void)REG_RD(I2C_SR2);
    return I2C_OK;
}

/* A free bus, START, the device addressed for writing and its register index sent, until
 * `sent` in SR1 (TXE: the next byte may follow; BTF: the index is on the wire). On an error the
 * transaction is already ended (fail). */
static int select_register(uint8_t addr, uint8_t reg, uint32_t sent)
{
    int err;
    if (!bus_free())
        return fail(I2C_TIMEOUT);
    if ((err = start((uint8_t)(addr << 1))) != I2C_OK)
        return fail(err);
    REG_WR(I2C_DR, reg);
    if ((err = wait_sr1(sent)) != I2C_OK)
        return fail(err);
    return I2C_OK;
}

int i2c_write_reg(uint8_t addr, uint8_t reg, uint8_t value)
{
    int err;
    if ((err = select_register(addr, reg, I2C_SR1_TXE)) != I2C_OK)
        return err;
    REG_WR(I2C_DR, value);
    if ((err = wait_sr1(I2C_SR1_BTF)) != I2C_OK)
        return fail(err);
    REG_SET(I2C_CR1, I2C_CR1_STOP);
    return I2C_OK;
}

int i2c_read_regs(uint8_t addr, uint8_t reg, uint8_t *buf, int n)
{
    int err;
    if ((err = select_register(addr, reg, I2C_SR1_BTF)) != I2C_OK)
        return err;
    /* Repeated START, then read: ACK every byte but the last, STOP before the last arrives. */
    REG_SET(I2C_CR1, I2C_CR1_ACK);
    if (n == 1)
        REG_CLR(I2C_CR1, I2C_CR1_ACK);
    if ((err = start((uint8_t)((addr << 1) | 1u))) != I2C_OK)
        return fail(err);
    if (n == 1)
        REG_SET(I2C_CR1, I2C_CR1_STOP);
    for (int k = 0; k < n; k++) {
        if ((err = wait_sr1(I2C_SR1_RXNE)) != I2C_OK)
            return fail(err);
        buf[k] = (uint8_t)REG_RD(I2C_DR);
        if (k == n - 2) {
            REG_CLR(I2C_CR1, I2C_CR1_ACK);
            REG_SET(I2C_CR1, I2C_CR1_STOP);
        }
    }
    return I2C_OK;
}
