"""Prints the table of run options in docs/cli.md from the option schema (declared once in
Rust, beside each config; `seabo.option_schema()`); tests/test_training_api.py checks
docs/cli.md against it.

Usage: python scripts/options_table.py
"""

import seabo


def table() -> str:
    rows = [
        "| option (`--flag` / keyword) | what it sets | value | default | also `annotate`, `info` |",
        "|---|---|---|---|---|",
    ]
    for o in seabo.option_schema():
        what = o["help"].rsplit(" [default: ", 1)[0]
        value = ", ".join(o["choices"]) if o["choices"] else o["type"].replace("_", " ")
        also = "yes" if o["labelling"] else ""
        rows.append(f"| `{o['flag']}` / `{o['name']}=` | {what} | {value} | {o['default']} | {also} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(table())
