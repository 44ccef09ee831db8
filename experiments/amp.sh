# Sourced by the training scripts: sets $amp for --policy.use_amp, "true" (the presets' bf16 autocast) where
# the CPU has native bf16 or its support is unknown, "false" where bf16 would be emulated (3.3x slower than fp32).
# AMP=true or AMP=false in the environment decides instead (e.g. fp32 on a bf16 CPU, to compare like with like).
case "${AMP:-}" in
  true|false) amp="$AMP" ;;
  "") amp="$(python -c "from clothflat.training.train import native_bf16_cpu; print(str(native_bf16_cpu() is not False).lower())")" ;;
  *) echo "AMP: '$AMP' is neither true nor false" >&2; exit 2 ;;
esac
