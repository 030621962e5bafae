//! `geowind features` (being written).

use crate::error::Result;
use clap::Args;

#[derive(Args, Debug)]
pub struct FeaturesArgs {}

pub fn run(_a: FeaturesArgs) -> Result<()> {
    Ok(())
}
