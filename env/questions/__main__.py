"""``python -m env.questions stats [--json]`` and ``python -m env.questions sample --seed S [--json]``."""

from env.questions.cli import main

if __name__ == "__main__":
    main()
