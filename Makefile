# penumbra: the two front-door commands.
#   make report   set up, run the default suite, write results.json and index.html into out/
#   make test     set up, run the tests
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: setup report test bench clean

setup:
	@bash scripts/setup.sh

report: setup
	$(BIN)/penumbra run --out $(OUT)
	@echo "report: $(OUT)/index.html (records in $(OUT)/results.json)"

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/penumbra bench raster

clean:
	rm -rf $(OUT) .pytest_cache
