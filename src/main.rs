fn main() {
    std::process::exit(fixedpipe::cli::main());
}
