# Sourced by the benchmark scripts: build tclrl (unless build=0) and export
# fmus/Feeder.fmu with it. Sets $tclrl.
tclrl=target/release/tclrl
if [ "${build:-1}" = 1 ]; then
    echo "== cargo build --release -p tclrl" >&2
    cargo build --release -p tclrl >&2
elif [ ! -x "$tclrl" ]; then
    echo "--no-build: $tclrl does not exist" >&2; exit 2
fi
echo "== export fmus/Feeder.fmu" >&2
mkdir -p fmus
"$tclrl" export modelica/TCLGrid.mo --model TCLGrid.Feeder -o fmus/Feeder.fmu >&2
