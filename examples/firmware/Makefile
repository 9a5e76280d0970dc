# A minimal firmware around an exported policy, for the emulated Cortex-M0+ (QEMU microbit)
# and Cortex-M4F (QEMU mps2-an386):
#     make TARGET=cortex-m4f run          (or TARGET=cortex-m0plus)
#     make MODEL=path/to/model.pt TARGET=cortex-m0plus size
# Needs hypersnn-codegen (the repository's .venv from `bash scripts/setup-env.sh`, else the
# one on PATH, or HYPERSNN=...), arm-none-eabi-gcc and qemu-system-arm.
# On real hardware keep main.c and board.h (set its BOARD_N_SENSORS and BOARD_N_ACTIONS),
# and build with your vendor's startup code, linker script and board_*.c instead of the
# emulator's.

MODEL ?= ../cartpole/snn8-hdc.pt
TARGET ?= cortex-m4f
BUILD ?= build/$(TARGET)
VENV ?= ../../.venv
# the repository's own install if there is one (the README's two commands make it and do
# not put it on PATH), else the one on PATH; checked before the export runs
HYPERSNN ?= $(or $(wildcard $(VENV)/bin/hypersnn-codegen),$(shell command -v hypersnn-codegen 2>/dev/null))
RUNTIME ?= ../../runtime/mcu/cortex_m
CC := arm-none-eabi-gcc
OPT ?= -Os

CPU_cortex-m0plus := -mcpu=cortex-m0plus -mthumb -mfloat-abi=soft
CPU_cortex-m4f := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
LD_cortex-m0plus := microbit.ld
LD_cortex-m4f := mps2.ld
MACHINE_cortex-m0plus := microbit
MACHINE_cortex-m4f := mps2-an386

ifeq ($(CPU_$(TARGET)),)
$(error TARGET=$(TARGET): expected cortex-m0plus or cortex-m4f)
endif

CFLAGS := -std=c99 $(OPT) -Wall -Wextra -Wpedantic -Werror $(CPU_$(TARGET)) \
          -ffunction-sections -fdata-sections -ffreestanding -I $(BUILD)/policy -I .
LDFLAGS := -nostdlib -nostartfiles -L $(RUNTIME) -T $(LD_$(TARGET)) -Wl,--gc-sections

# Which model the export in $(BUILD) came from: its absolute path and the SHA-256 of its
# bytes. The stamp is rewritten only when either differs, so the export reruns when
# MODEL= names another file or the file changes (a file's date alone would keep the
# previous policy when MODEL= switches to an older file).
STAMP := $(BUILD)/policy/model.stamp

.PHONY: all run size clean FORCE
all: $(BUILD)/firmware.elf

$(STAMP): FORCE
	@test -f '$(MODEL)' || { echo "MODEL=$(MODEL): no such file" >&2; exit 2; }
	@mkdir -p $(@D)
	@{ sha256sum < '$(MODEL)' 2>/dev/null || shasum -a 256 < '$(MODEL)'; } | cut -d' ' -f1 > $@.new
	@echo '$(abspath $(MODEL))' >> $@.new
	@if cmp -s $@.new $@; then rm -f $@.new; else mv -f $@.new $@; fi

$(BUILD)/policy/policy.h: $(STAMP)
	@command -v '$(HYPERSNN)' >/dev/null 2>&1 || { echo "hypersnn-codegen not found (HYPERSNN='$(HYPERSNN)'): \
	run 'bash scripts/setup-env.sh' in the repository (it makes .venv), or pass HYPERSNN=/path/to/hypersnn-codegen" >&2; \
	exit 2; }
	'$(HYPERSNN)' export '$(MODEL)' --name policy --out $(BUILD)/policy

$(BUILD)/firmware.elf: main.c board.h board_qemu_cartpole.c $(BUILD)/policy/policy.h
	$(CC) $(CFLAGS) main.c board_qemu_cartpole.c $(RUNTIME)/startup.c $(LDFLAGS) -lgcc -o $@

run: $(BUILD)/firmware.elf
	qemu-system-arm -M $(MACHINE_$(TARGET)) -nographic -semihosting-config enable=on,target=native -kernel $<

size: $(BUILD)/firmware.elf
	arm-none-eabi-size $<

clean:
	rm -rf build
