# CMake toolchain file: arm-none-eabi-gcc for a Cortex-M4F (single-precision FPU, hard-float
# calling convention), bare metal. Use it with
#     cmake -S example -B build -DCMAKE_TOOLCHAIN_FILE=$PWD/example/cmake/arm-none-eabi-cortex-m4f.cmake
# (a relative path is looked up in the build folder, then in example/: cmake/... also works).
# arm-none-eabi-gcc is found on PATH. For another core change the flags below (Cortex-M0+:
# -mcpu=cortex-m0plus -mthumb -mfloat-abi=soft, no -mfpu).
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_ASM_COMPILER arm-none-eabi-gcc)

# The core's instruction set and FPU. CMake passes these to the link line too, where they
# pick the matching libgcc and newlib (a hard-float multilib). They are CMAKE_C_FLAGS'
# initial value: a -DCMAKE_C_FLAGS=... on the command line replaces them (give them there
# too, or add your flags with target_compile_options instead).
set(CMAKE_C_FLAGS_INIT "-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16")
set(CMAKE_ASM_FLAGS_INIT "${CMAKE_C_FLAGS_INIT}")

# Bare metal: CMake's compiler check cannot link a program without the board's startup code
# and linker script, so it only compiles one into a library.
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)

# Programs (code generators) come from the host; headers and libraries never do.
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
