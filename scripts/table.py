"""Markdown tables for the benchmark scripts."""


def print_table(header: list[str], rows: list[tuple]) -> None:
    """Print `rows` under `header` as a Markdown table."""
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(str(cell) for cell in row) + " |")
