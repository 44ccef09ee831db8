# Sourced by the training scripts: sets $amp for --policy.use_amp, "true" (the presets' bf16 autocast) where
# the CPU has native bf16 or its support is unknown, "false" where bf16 would be emulated (3.3x slower than fp32).
amp="$(python -c "from clothflat.training.train import native_bf16_cpu; print(str(native_bf16_cpu() is not False).lower())")"
