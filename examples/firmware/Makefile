# A minimal firmware around an exported policy, for the emulated Cortex-M0+ (QEMU microbit)
# and Cortex-M4F (QEMU mps2-an386):
#     make TARGET=cortex-m4f run          (or TARGET=cortex-m0plus)
#     make MODEL=path/to/model.pt TARGET=cortex-m0plus size
# Needs hypersnn-codegen on PATH (or HYPERSNN=...), arm-none-eabi-gcc and qemu-system-arm.
# On real hardware keep main.c and board.h, and build with your vendor's startup code,
# linker script and board_*.c instead of the emulator's.

MODEL ?= ../cartpole/snn8-hdc.pt
TARGET ?= cortex-m4f
BUILD ?= build/$(TARGET)
HYPERSNN ?= hypersnn-codegen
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

.PHONY: all run size clean
all: $(BUILD)/firmware.elf

$(BUILD)/policy/policy.h: $(MODEL)
	$(HYPERSNN) export $(MODEL) --name policy --out $(BUILD)/policy

$(BUILD)/firmware.elf: main.c board.h board_qemu_cartpole.c $(BUILD)/policy/policy.h
	$(CC) $(CFLAGS) main.c board_qemu_cartpole.c $(RUNTIME)/startup.c $(LDFLAGS) -lgcc -o $@

run: $(BUILD)/firmware.elf
	qemu-system-arm -M $(MACHINE_$(TARGET)) -nographic -semihosting-config enable=on,target=native -kernel $<

size: $(BUILD)/firmware.elf
	arm-none-eabi-size $<

clean:
	rm -rf build
