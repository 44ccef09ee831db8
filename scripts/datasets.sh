# Sourced by the bar scripts: `ensure_datasets DIR...` generates each missing dataset folder from the recipe
# its name gives (datasets/<name>.yaml), on 2 workers, continuing an interrupted generation.
ensure_datasets() {
  local dir
  for dir in "$@"; do
    [ -f "$dir/meta/clothflat.json" ] || clothflat generate "$(basename "$dir")" --out "$dir" --workers 2 --resume
  done
}
