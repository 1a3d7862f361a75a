#include "fake_regs.h"

#include <stdio.h>
#include <string.h>

#include "board.h"
#include "hw.h"
#include "stm32f4.h"

#define NREG 512
static uint32_t reg_addr[NREG], reg_val[NREG], reg_reads[NREG], reg_writes[NREG], reg_last[NREG];
static int nreg;

static int i2c_mode, crystal = 1, dma_stuck, scl_pulses;
static uint8_t mpu[128];
static char log_buf[4096];
/* The I2C model: after START, an address byte; writing: the first byte sets the register
 * pointer, later ones write registers; reading: bytes from the pointer on. */
static int i2c_phase; /* 0 idle, 1 START sent, 2 addressed */
static int i2c_read, i2c_first, i2c_last; /* i2c_last: STOP came during a read: one more byte */
static uint8_t i2c_ptr;
static uint32_t sr1;

static int slot(uint32_t addr)
{
    for (int k = 0; k < nreg; k++)
        if (reg_addr[k] == addr)
            return k;
    reg_addr[nreg] = addr;
    reg_val[nreg] = 0;
    return nreg++;
}

static void logf_(const char *s)
{
    size_t n = strlen(log_buf);
    snprintf(log_buf + n, sizeof log_buf - n, "%s%s", n ? " " : "", s);
}

void fake_reset(void)
{
    nreg = 0;
    memset(reg_reads, 0, sizeof reg_reads);
    memset(reg_writes, 0, sizeof reg_writes);
    i2c_mode = FAKE_I2C_OK;
    scl_pulses = 0;
    crystal = 1;
    dma_stuck = 0;
    memset(mpu, 0, sizeof mpu);
    mpu[0x75] = 0x68;
    log_buf[0] = 0;
    i2c_phase = 0;
    i2c_last = 0;
    sr1 = 0;
}

void fake_i2c_mode(int mode)
{
    i2c_mode = mode;
    mpu[0x75] = mode == FAKE_I2C_WRONG_ID ? 0x70 : 0x68;
}

void fake_rcc_crystal(int present)
{
    crystal = present;
}

void fake_dma_stuck(int stuck)
{
    dma_stuck = stuck;
}

uint8_t *fake_mpu_regs(void)
{
    return mpu;
}

const char *fake_i2c_log(void)
{
    return log_buf;
}

uint32_t fake_reads(uint32_t addr)
{
    return reg_reads[slot(addr)];
}

uint32_t fake_writes(uint32_t addr)
{
    return reg_writes[slot(addr)];
}

uint32_t fake_last_write(uint32_t addr)
{
    return reg_last[slot(addr)];
}

uint32_t fake_peek(uint32_t addr)
{
    if (addr == I2C_SR1)
        return sr1;
    return reg_val[slot(addr)];
}

uint32_t fake_read(uint32_t addr)
{
    int k = slot(addr);
    reg_reads[k]++;
    if (addr == I2C_SR1)
        return i2c_mode == FAKE_I2C_DEAD ? 0u : sr1;
    if (addr == I2C_SR2) {
        if (sr1 & I2C_SR1_ADDR) { /* SR1 then SR2 clears ADDR */
            sr1 &= ~I2C_SR1_ADDR;
            if (i2c_read)
                sr1 |= I2C_SR1_RXNE;
            else
                sr1 |= I2C_SR1_TXE;
        }
        /* FAKE_I2C_STUCK: a slave holds SDA until nine clocks on SCL free it */
        return i2c_mode == FAKE_I2C_STUCK && scl_pulses < 9 ? I2C_SR2_BUSY : 0u;
    }
    if (addr == I2C_DR && i2c_read && i2c_phase == 2) {
        uint8_t v = mpu[i2c_ptr & 0x7Fu];
        char s[16];
        snprintf(s, sizeof s, "R%02X", v);
        logf_(s);
        i2c_ptr++;
        if (i2c_last) { /* that was the last byte: the bus is free */
            i2c_last = 0;
            i2c_phase = 0;
            sr1 = 0;
        } else {
            sr1 |= I2C_SR1_RXNE; /* the device keeps sending until the master stops it */
        }
        return v;
    }
    return reg_val[k];
}

void fake_write(uint32_t addr, uint32_t v)
{
    int k = slot(addr);
    reg_writes[k]++;
    reg_last[k] = v;
    if (addr == GPIO_BSRR(FW_I2C_SCL_PORT) && (v & (1u << (FW_I2C_SCL_PIN + 16))))
        scl_pulses++; /* SCL driven low: one clock */
    if (addr == RCC_CR) {
        v &= ~(RCC_CR_HSERDY | RCC_CR_PLLRDY | RCC_CR_HSIRDY);
        if (v & RCC_CR_HSION)
            v |= RCC_CR_HSIRDY;
        if ((v & RCC_CR_HSEON) && crystal)
            v |= RCC_CR_HSERDY;
        if ((v & RCC_CR_PLLON) && crystal)
            v |= RCC_CR_PLLRDY;
    } else if (addr == RCC_CFGR) {
        v = (v & ~RCC_CFGR_SWS_MASK) | ((v & RCC_CFGR_SW_MASK) << 2);
    } else if (addr == I2C_CR1) {
        if (v & I2C_CR1_SWRST) {
            logf_("RST");
            i2c_phase = 0;
            sr1 = 0;
        }
        if (v & I2C_CR1_START) {
            logf_("S");
            i2c_phase = 1;
            sr1 = I2C_SR1_SB;
            v &= ~I2C_CR1_START; /* the hardware clears it */
        }
        if (v & I2C_CR1_STOP) {
            logf_("P");
            if (i2c_phase == 2 && i2c_read) {
                i2c_last = 1; /* the byte on its way still arrives */
            } else {
                i2c_phase = 0;
                sr1 = 0;
            }
            v &= ~I2C_CR1_STOP;
        }
    } else if (addr == I2C_SR1) {
        sr1 &= v | ~(I2C_SR1_AF | I2C_SR1_BERR | I2C_SR1_ARLO); /* rc_w0 bits */
    } else if (addr == I2C_DR && i2c_phase == 1) {
        char s[16];
        i2c_read = (int)(v & 1u);
        snprintf(s, sizeof s, "A%02X%c", (unsigned)((v >> 1) & 0x7Fu), i2c_read ? 'R' : 'W');
        logf_(s);
        sr1 &= ~I2C_SR1_SB;
        if ((v >> 1) == 0x68u && i2c_mode != FAKE_I2C_NACK) {
            sr1 |= I2C_SR1_ADDR;
            i2c_phase = 2;
            i2c_first = 1;
        } else {
            sr1 |= I2C_SR1_AF;
            i2c_phase = 0;
        }
    } else if (addr == I2C_DR && i2c_phase == 2 && !i2c_read) {
        char s[16];
        snprintf(s, sizeof s, "W%02X", (unsigned)(v & 0xFFu));
        logf_(s);
        if (i2c_first)
            i2c_ptr = (uint8_t)v;
        else
            mpu[i2c_ptr++ & 0x7Fu] = (uint8_t)v;
        i2c_first = 0;
        sr1 |= I2C_SR1_TXE | I2C_SR1_BTF;
    } else if (addr >= DMA_SCR(0) && addr <= DMA_SCR(7) && ((addr - DMA_SCR(0)) % 0x18u) == 0) {
        /* A transfer "finishes" at once (EN drops) unless the test makes it stuck; clearing
         * EN always works. */
        if ((v & DMA_SCR_EN) && !dma_stuck)
            v &= ~DMA_SCR_EN;
    }
    reg_val[k] = v;
}
