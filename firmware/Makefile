# rtcldl motor-controller firmware for the Arduino Nano (ATmega328P, 16 MHz), plain avr-libc.
#
#   make                  firmware (build/rtcldl_nano.elf, .hex), host tests, emulator harness
#   make firmware         only the AVR build (needs gcc-avr, avr-libc)
#   make check            host tests: vectors, device logic, fuzz (ASan+UBSan when available)
#   make harness          simavr harness build/simharness (needs libsimavr-dev, libsimavrparts1)
#   make hangtest         a test ELF that hangs at the first STOP (for the watchdog test)
#   make upload PORT=/dev/ttyUSB0   flash a Nano with avrdude (old bootloader: BAUD=57600)
#
# Everything is written to build/ (or BUILD=...).

BUILD ?= build
NAME := rtcldl_nano
MCU := atmega328p
F_CPU := 16000000UL

AVR_CC ?= avr-gcc
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE ?= avr-size
HOST_CC ?= gcc

PORT ?= /dev/ttyUSB0
BAUD ?= 115200
PROGRAMMER ?= arduino

FLASH_LIMIT := 30720
RAM_LIMIT := 1536

AVR_CFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -std=gnu99 -Wall -Wextra -Werror \
	-ffunction-sections -fdata-sections -fshort-enums
AVR_LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections

HOST_CFLAGS := -std=c99 -O1 -g -Wall -Wextra -Werror -Isrc
SAN_FLAGS := $(shell echo 'int main(void){return 0;}' | \
	$(HOST_CC) -x c - -fsanitize=address,undefined -o /dev/null 2>/dev/null && \
	echo -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)

SIM_CFLAGS := -std=gnu99 -O2 -Wall -Wextra -I/usr/include/simavr -Isrc
SIM_LIBS := -lsimavr -lsimavrparts -lpthread -lutil

FW_SRC := src/main.c src/device.c src/proto.c
FW_HDR := src/device.h src/proto.h
ELF := $(BUILD)/$(NAME).elf
HEX := $(BUILD)/$(NAME).hex

.PHONY: all firmware size check host harness hangtest upload clean

all: firmware host harness hangtest

firmware: $(HEX) size

$(ELF): $(FW_SRC) $(FW_HDR) | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) $(AVR_LDFLAGS) $(FW_SRC) -o $@

# A test build whose main loop hangs at the first STOP (the watchdog test); never flash it.
hangtest: $(BUILD)/$(NAME)_hangtest.elf

$(BUILD)/$(NAME)_hangtest.elf: $(FW_SRC) $(FW_HDR) | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -DFW_TEST_HANG $(AVR_LDFLAGS) $(FW_SRC) -o $@

$(HEX): $(ELF)
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

# Flash = .text + .data, RAM = .data + .bss + .noinit (the stack comes out of what is left).
size: $(ELF)
	@$(AVR_SIZE) -A $(ELF) | awk -v fl=$(FLASH_LIMIT) -v rl=$(RAM_LIMIT) ' \
		$$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} $$1==".noinit"{n=$$2} \
		END { f=t+d; r=d+b+n; \
		printf "firmware: flash %d bytes (%.1f KB; limit %d), RAM %d bytes static (limit %d; the stack uses the rest of 2048)\n", f, f/1024, fl, r, rl; \
		if (f > fl || r > rl) { print "firmware: over the limit" > "/dev/stderr"; exit 1 } }'

host: $(BUILD)/test_protocol $(BUILD)/fuzz_protocol $(BUILD)/libfwproto.so

$(BUILD)/test_protocol: test/test_protocol.c src/proto.c src/device.c $(FW_HDR) | $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) test/test_protocol.c src/proto.c src/device.c -o $@

$(BUILD)/fuzz_protocol: test/fuzz_protocol.c src/proto.c src/device.c $(FW_HDR) | $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) test/fuzz_protocol.c src/proto.c src/device.c -o $@

# The C protocol code as a shared library, for the Python cross-checks (ctypes).
$(BUILD)/libfwproto.so: src/proto.c src/device.c $(FW_HDR) | $(BUILD)
	$(HOST_CC) -std=c99 -O2 -Wall -Wextra -Werror -shared -fPIC src/proto.c src/device.c -o $@

check: host
	$(BUILD)/test_protocol protocol_vectors.txt
	$(BUILD)/fuzz_protocol 200000 1

harness: $(BUILD)/simharness

$(BUILD)/simharness: sim/harness.c src/proto.c src/proto.h | $(BUILD)
	$(HOST_CC) $(SIM_CFLAGS) sim/harness.c src/proto.c -o $@ $(SIM_LIBS)

upload: $(HEX)
	avrdude -p $(MCU) -c $(PROGRAMMER) -P $(PORT) -b $(BAUD) -D -U flash:w:$(HEX):i

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)
