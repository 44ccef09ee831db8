# Sourced by the bar scripts: `ensure_datasets DIR...` generates each missing dataset folder from the recipe
# its name gives (datasets/<name>.yaml), on 2 workers, continuing an interrupted generation;
# `cache_datasets DIR...` decodes each into its training cache once, before two trainings would race to.
ensure_datasets() {
  local dir
  for dir in "$@"; do
    [ -f "$dir/meta/clothflat.json" ] || clothflat generate "$(basename "$dir")" --out "$dir" --workers 2 --resume
  done
}
cache_datasets() {
  local dir
  for dir in "$@"; do
    python -c "from clothflat.data.cache import build_cache; build_cache('$dir')"
  done
}
