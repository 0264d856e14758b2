# Build the interreality firmware for an Arduino Uno or Nano (ATmega328P, 16 MHz)
# with Debian's AVR toolchain (gcc-avr, avr-libc, binutils-avr).
MCU ?= atmega328p
F_CPU ?= 16000000UL
PORT ?= /dev/ttyACM0
CC = avr-gcc
OBJCOPY = avr-objcopy
CFLAGS = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -std=c99 -Wall -Wextra -Werror
OUT ?= build
# the simavr board (sim/irr_board.c) is a host program: Debian's simavr, libsimavr-dev
HOSTCC ?= gcc
SIMAVR_INC ?= /usr/include/simavr

all: $(OUT)/interreality.hex

$(OUT)/interreality.elf: interreality.c protocol.h
	mkdir -p $(OUT)
	$(CC) $(CFLAGS) -o $@ interreality.c

$(OUT)/interreality.hex: $(OUT)/interreality.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

# the firmware and the board that runs it under simavr (tests/test_firmware_sim.py)
sim: $(OUT)/interreality.elf $(OUT)/irr_board

$(OUT)/irr_board: sim/irr_board.c
	mkdir -p $(OUT)
	$(HOSTCC) -O2 -std=gnu11 -Wall -Wextra -Werror -I$(SIMAVR_INC) -o $@ $< -lsimavr -lm

flash: $(OUT)/interreality.hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b 115200 -U flash:w:$<:i

clean:
	rm -rf $(OUT)

.PHONY: all sim flash clean
