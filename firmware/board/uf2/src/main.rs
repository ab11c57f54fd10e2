//! `elf2uf2 IN.elf OUT.uf2`: writes the RP2040 UF2 image of an ELF file and prints its size.

use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, output] = args.as_slice() else {
        eprintln!("usage: elf2uf2 IN.elf OUT.uf2");
        return ExitCode::from(2);
    };
    let elf = match std::fs::read(input) {
        Ok(elf) => elf,
        Err(e) => {
            eprintln!("elf2uf2: cannot read {input}: {e}");
            return ExitCode::FAILURE;
        }
    };
    let image = match mbot_uf2::elf_to_uf2(&elf, mbot_uf2::RP2040_FAMILY_ID) {
        Ok(image) => image,
        Err(e) => {
            eprintln!("elf2uf2: {input}: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = std::fs::write(output, &image) {
        eprintln!("elf2uf2: cannot write {output}: {e}");
        return ExitCode::FAILURE;
    }
    println!(
        "{output}: {} blocks, {} bytes of flash",
        image.len() / mbot_uf2::BLOCK_BYTES,
        image.len() / mbot_uf2::BLOCK_BYTES * mbot_uf2::PAYLOAD_BYTES
    );
    ExitCode::SUCCESS
}
