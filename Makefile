# penumbra: the two front-door commands.
#   make report   set up, render the default suite, write the report into out/
#   make test     set up, run the tests
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: setup report test bench clean

setup:
	@bash scripts/setup.sh

report: setup
	@mkdir -p $(OUT)/scenes
	$(BIN)/penumbra render box_on_plane --out $(OUT)/box_on_plane.png
	$(BIN)/penumbra render box_on_plane --out $(OUT)/box_on_plane.exr
	@for s in $$($(BIN)/python -c "from scenes import library; print(' '.join(n for n, _ in library()))"); do \
	  $(BIN)/penumbra render $$s --out $(OUT)/scenes/$$s.png || exit 1; \
	done
	@echo "report: images in $(OUT)/ (the default scene as PNG + EXR, every library scene in $(OUT)/scenes/)"

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/penumbra bench raster

clean:
	rm -rf $(OUT) .pytest_cache
