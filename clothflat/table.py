"""Markdown tables for the benchmark, experiment and user scripts (benchmarks/, experiments/, scripts/)."""


def markdown_table(header: list[str], rows: list[tuple]) -> str:
    """`rows` under `header` as a Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def print_table(header: list[str], rows: list[tuple]) -> None:
    """Print `rows` under `header` as a Markdown table."""
    print(markdown_table(header, rows))
