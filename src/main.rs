fn main() {
    std::process::exit(geowind::cli::main());
}
