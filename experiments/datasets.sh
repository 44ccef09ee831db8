# Sourced by the bar scripts: `ensure_datasets DIR...` generates each missing dataset folder from the recipe
# its name gives (datasets/<name>.yaml; a version suffix is dropped: small-half-v2 -> small-half), on 2 workers,
# continuing an interrupted generation;
# `cache_datasets DIR...` decodes each into its training cache once, before two trainings would race to.
ensure_datasets() {
  local dir recipe
  for dir in "$@"; do
    recipe="$(basename "$dir" | sed -E 's/-v[0-9]+(\.[0-9]+)*$//')"
    [ -f "$dir/meta/clothflat.json" ] || clothflat generate "$recipe" --out "$dir" --workers 2 --resume
  done
}
cache_datasets() {
  local dir
  for dir in "$@"; do
    python -c "from clothflat.data.cache import build_cache; build_cache('$dir')"
  done
}
