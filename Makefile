# penumbra: the two front-door commands.
#   make report   set up, run the stress suite and the default suite, write
#                 results.json, stress.json and index.html into out/ (thresholds.toml's
#                 verdicts in the report), then print the CI verdict
#   make test     set up, run the tests
#   make check    the CI verdict of out/results.json against thresholds.toml (+ JUnit XML)
#   make mutants  developer tool, not part of `make test`: plausible one-line bugs, each in a
#                 temporary copy of the tree, must each fail their tests (scripts/mutants.py;
#                 MUTANTS_FLAGS="--only ID,ID --jobs N" passes options)
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: setup report check test bench mutants clean

setup:
	@bash scripts/setup.sh

report: setup
	$(BIN)/penumbra stress --out $(OUT) || [ $$? -eq 1 ]
	$(BIN)/penumbra run --out $(OUT) --thresholds thresholds.toml
	$(BIN)/penumbra check $(OUT)/results.json --thresholds thresholds.toml --junit $(OUT)/junit.xml || [ $$? -eq 1 ]
	@echo "report: $(OUT)/index.html (records in $(OUT)/results.json, stress cases in $(OUT)/stress.json)"

check:
	$(BIN)/penumbra check $(OUT)/results.json --thresholds thresholds.toml --junit $(OUT)/junit.xml

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/penumbra bench raster

mutants: setup
	$(BIN)/python scripts/mutants.py $(MUTANTS_FLAGS)

clean:
	rm -rf $(OUT) .pytest_cache
